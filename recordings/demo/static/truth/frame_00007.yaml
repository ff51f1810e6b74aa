frame: 7
time_s: 0.28
kind: static
global_scale: 1
occluder: ~
diff: diff_00007.exr
seed: 7
sensor_seed: 14
