frame: 87
time_s: 3.48
kind: static
global_scale: 1
occluder: ~
diff: diff_00087.exr
seed: 7
sensor_seed: 94
