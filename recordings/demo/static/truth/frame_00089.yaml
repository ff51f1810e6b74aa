frame: 89
time_s: 3.56
kind: static
global_scale: 1
occluder: ~
diff: diff_00089.exr
seed: 7
sensor_seed: 96
