frame: 3
time_s: 0.12
kind: static
global_scale: 1
occluder: ~
diff: diff_00003.exr
seed: 7
sensor_seed: 10
