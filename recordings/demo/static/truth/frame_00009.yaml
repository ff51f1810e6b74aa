frame: 9
time_s: 0.36
kind: static
global_scale: 1
occluder: ~
diff: diff_00009.exr
seed: 7
sensor_seed: 16
