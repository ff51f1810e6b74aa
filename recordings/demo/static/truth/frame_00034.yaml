frame: 34
time_s: 1.36
kind: static
global_scale: 1
occluder: ~
diff: diff_00034.exr
seed: 7
sensor_seed: 41
