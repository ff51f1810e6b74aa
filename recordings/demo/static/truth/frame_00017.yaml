frame: 17
time_s: 0.68
kind: static
global_scale: 1
occluder: ~
diff: diff_00017.exr
seed: 7
sensor_seed: 24
