frame: 29
time_s: 1.16
kind: static
global_scale: 1
occluder: ~
diff: diff_00029.exr
seed: 7
sensor_seed: 36
