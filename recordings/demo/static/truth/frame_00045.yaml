frame: 45
time_s: 1.8
kind: static
global_scale: 1
occluder: ~
diff: diff_00045.exr
seed: 7
sensor_seed: 52
