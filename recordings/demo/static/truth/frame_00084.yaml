frame: 84
time_s: 3.36
kind: static
global_scale: 1
occluder: ~
diff: diff_00084.exr
seed: 7
sensor_seed: 91
