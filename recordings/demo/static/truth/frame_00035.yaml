frame: 35
time_s: 1.4
kind: static
global_scale: 1
occluder: ~
diff: diff_00035.exr
seed: 7
sensor_seed: 42
