frame: 67
time_s: 2.68
kind: static
global_scale: 1
occluder: ~
diff: diff_00067.exr
seed: 7
sensor_seed: 74
