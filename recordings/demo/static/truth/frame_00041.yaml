frame: 41
time_s: 1.64
kind: static
global_scale: 1
occluder: ~
diff: diff_00041.exr
seed: 7
sensor_seed: 48
