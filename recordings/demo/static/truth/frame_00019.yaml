frame: 19
time_s: 0.76
kind: static
global_scale: 1
occluder: ~
diff: diff_00019.exr
seed: 7
sensor_seed: 26
