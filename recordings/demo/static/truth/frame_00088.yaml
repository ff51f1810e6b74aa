frame: 88
time_s: 3.52
kind: static
global_scale: 1
occluder: ~
diff: diff_00088.exr
seed: 7
sensor_seed: 95
