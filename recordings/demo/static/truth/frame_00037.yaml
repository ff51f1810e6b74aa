frame: 37
time_s: 1.48
kind: static
global_scale: 1
occluder: ~
diff: diff_00037.exr
seed: 7
sensor_seed: 44
