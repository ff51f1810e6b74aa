frame: 52
time_s: 2.08
kind: static
global_scale: 1
occluder: ~
diff: diff_00052.exr
seed: 7
sensor_seed: 59
