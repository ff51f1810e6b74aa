frame: 68
time_s: 2.72
kind: static
global_scale: 1
occluder: ~
diff: diff_00068.exr
seed: 7
sensor_seed: 75
