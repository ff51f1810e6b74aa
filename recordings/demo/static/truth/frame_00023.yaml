frame: 23
time_s: 0.92
kind: static
global_scale: 1
occluder: ~
diff: diff_00023.exr
seed: 7
sensor_seed: 30
