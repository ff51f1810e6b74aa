frame: 59
time_s: 2.36
kind: static
global_scale: 1
occluder: ~
diff: diff_00059.exr
seed: 7
sensor_seed: 66
