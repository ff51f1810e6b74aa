frame: 69
time_s: 2.76
kind: static
global_scale: 1
occluder: ~
diff: diff_00069.exr
seed: 7
sensor_seed: 76
