frame: 28
time_s: 1.12
kind: static
global_scale: 1
occluder: ~
diff: diff_00028.exr
seed: 7
sensor_seed: 35
