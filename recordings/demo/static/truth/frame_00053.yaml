frame: 53
time_s: 2.12
kind: static
global_scale: 1
occluder: ~
diff: diff_00053.exr
seed: 7
sensor_seed: 60
