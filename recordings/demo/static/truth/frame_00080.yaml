frame: 80
time_s: 3.2
kind: static
global_scale: 1
occluder: ~
diff: diff_00080.exr
seed: 7
sensor_seed: 87
