frame: 76
time_s: 3.04
kind: static
global_scale: 1
occluder: ~
diff: diff_00076.exr
seed: 7
sensor_seed: 83
