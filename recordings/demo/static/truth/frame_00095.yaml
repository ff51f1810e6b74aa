frame: 95
time_s: 3.8
kind: static
global_scale: 1
occluder: ~
diff: diff_00095.exr
seed: 7
sensor_seed: 102
