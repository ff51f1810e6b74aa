frame: 75
time_s: 3
kind: static
global_scale: 1
occluder: ~
diff: diff_00075.exr
seed: 7
sensor_seed: 82
