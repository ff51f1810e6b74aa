frame: 49
time_s: 1.96
kind: static
global_scale: 1
occluder: ~
diff: diff_00049.exr
seed: 7
sensor_seed: 56
