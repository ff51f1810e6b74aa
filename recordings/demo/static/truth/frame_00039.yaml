frame: 39
time_s: 1.56
kind: static
global_scale: 1
occluder: ~
diff: diff_00039.exr
seed: 7
sensor_seed: 46
