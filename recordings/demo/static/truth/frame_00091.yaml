frame: 91
time_s: 3.64
kind: static
global_scale: 1
occluder: ~
diff: diff_00091.exr
seed: 7
sensor_seed: 98
