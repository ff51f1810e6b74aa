frame: 77
time_s: 3.08
kind: static
global_scale: 1
occluder: ~
diff: diff_00077.exr
seed: 7
sensor_seed: 84
