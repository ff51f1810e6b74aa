frame: 93
time_s: 3.72
kind: static
global_scale: 1
occluder: ~
diff: diff_00093.exr
seed: 7
sensor_seed: 100
