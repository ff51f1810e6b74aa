frame: 12
time_s: 0.48
kind: static
global_scale: 1
occluder: ~
diff: diff_00012.exr
seed: 7
sensor_seed: 19
