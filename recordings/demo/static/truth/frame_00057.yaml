frame: 57
time_s: 2.28
kind: static
global_scale: 1
occluder: ~
diff: diff_00057.exr
seed: 7
sensor_seed: 64
