frame: 56
time_s: 2.24
kind: static
global_scale: 1
occluder: ~
diff: diff_00056.exr
seed: 7
sensor_seed: 63
