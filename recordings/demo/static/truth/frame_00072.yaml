frame: 72
time_s: 2.88
kind: static
global_scale: 1
occluder: ~
diff: diff_00072.exr
seed: 7
sensor_seed: 79
