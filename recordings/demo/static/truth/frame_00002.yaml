frame: 2
time_s: 0.08
kind: static
global_scale: 1
occluder: ~
diff: diff_00002.exr
seed: 7
sensor_seed: 9
