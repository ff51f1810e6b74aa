frame: 24
time_s: 0.96
kind: static
global_scale: 1
occluder: ~
diff: diff_00024.exr
seed: 7
sensor_seed: 31
