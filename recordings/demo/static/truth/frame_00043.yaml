frame: 43
time_s: 1.72
kind: static
global_scale: 1
occluder: ~
diff: diff_00043.exr
seed: 7
sensor_seed: 50
