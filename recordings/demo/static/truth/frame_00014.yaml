frame: 14
time_s: 0.56
kind: static
global_scale: 1
occluder: ~
diff: diff_00014.exr
seed: 7
sensor_seed: 21
