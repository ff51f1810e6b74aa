frame: 40
time_s: 1.6
kind: static
global_scale: 1
occluder: ~
diff: diff_00040.exr
seed: 7
sensor_seed: 47
