frame: 32
time_s: 1.28
kind: static
global_scale: 1
occluder: ~
diff: diff_00032.exr
seed: 7
sensor_seed: 39
