frame: 81
time_s: 3.24
kind: static
global_scale: 1
occluder: ~
diff: diff_00081.exr
seed: 7
sensor_seed: 88
