frame: 86
time_s: 3.44
kind: static
global_scale: 1
occluder: ~
diff: diff_00086.exr
seed: 7
sensor_seed: 93
