frame: 79
time_s: 3.16
kind: static
global_scale: 1
occluder: ~
diff: diff_00079.exr
seed: 7
sensor_seed: 86
