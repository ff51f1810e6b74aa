frame: 94
time_s: 3.76
kind: static
global_scale: 1
occluder: ~
diff: diff_00094.exr
seed: 7
sensor_seed: 101
