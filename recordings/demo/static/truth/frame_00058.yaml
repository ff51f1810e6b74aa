frame: 58
time_s: 2.32
kind: static
global_scale: 1
occluder: ~
diff: diff_00058.exr
seed: 7
sensor_seed: 65
