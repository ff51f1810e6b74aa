frame: 48
time_s: 1.92
kind: static
global_scale: 1
occluder: ~
diff: diff_00048.exr
seed: 7
sensor_seed: 55
