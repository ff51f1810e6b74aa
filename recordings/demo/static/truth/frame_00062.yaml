frame: 62
time_s: 2.48
kind: static
global_scale: 1
occluder: ~
diff: diff_00062.exr
seed: 7
sensor_seed: 69
