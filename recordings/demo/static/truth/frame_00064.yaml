frame: 64
time_s: 2.56
kind: static
global_scale: 1
occluder: ~
diff: diff_00064.exr
seed: 7
sensor_seed: 71
