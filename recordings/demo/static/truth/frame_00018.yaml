frame: 18
time_s: 0.72
kind: static
global_scale: 1
occluder: ~
diff: diff_00018.exr
seed: 7
sensor_seed: 25
