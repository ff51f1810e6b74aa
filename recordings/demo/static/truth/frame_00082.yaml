frame: 82
time_s: 3.28
kind: static
global_scale: 1
occluder: ~
diff: diff_00082.exr
seed: 7
sensor_seed: 89
