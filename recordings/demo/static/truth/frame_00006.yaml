frame: 6
time_s: 0.24
kind: static
global_scale: 1
occluder: ~
diff: diff_00006.exr
seed: 7
sensor_seed: 13
