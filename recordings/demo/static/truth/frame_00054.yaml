frame: 54
time_s: 2.16
kind: static
global_scale: 1
occluder: ~
diff: diff_00054.exr
seed: 7
sensor_seed: 61
