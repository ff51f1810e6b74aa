frame: 46
time_s: 1.84
kind: static
global_scale: 1
occluder: ~
diff: diff_00046.exr
seed: 7
sensor_seed: 53
