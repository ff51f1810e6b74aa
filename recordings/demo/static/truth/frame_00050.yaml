frame: 50
time_s: 2
kind: static
global_scale: 1
occluder: ~
diff: diff_00050.exr
seed: 7
sensor_seed: 57
