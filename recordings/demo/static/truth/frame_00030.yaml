frame: 30
time_s: 1.2
kind: static
global_scale: 1
occluder: ~
diff: diff_00030.exr
seed: 7
sensor_seed: 37
