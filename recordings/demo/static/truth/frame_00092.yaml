frame: 92
time_s: 3.68
kind: static
global_scale: 1
occluder: ~
diff: diff_00092.exr
seed: 7
sensor_seed: 99
