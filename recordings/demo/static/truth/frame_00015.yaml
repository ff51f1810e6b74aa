frame: 15
time_s: 0.6
kind: static
global_scale: 1
occluder: ~
diff: diff_00015.exr
seed: 7
sensor_seed: 22
