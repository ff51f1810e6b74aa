frame: 70
time_s: 2.8
kind: static
global_scale: 1
occluder: ~
diff: diff_00070.exr
seed: 7
sensor_seed: 77
