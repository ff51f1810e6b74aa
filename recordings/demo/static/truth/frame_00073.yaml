frame: 73
time_s: 2.92
kind: static
global_scale: 1
occluder: ~
diff: diff_00073.exr
seed: 7
sensor_seed: 80
