frame: 65
time_s: 2.6
kind: static
global_scale: 1
occluder: ~
diff: diff_00065.exr
seed: 7
sensor_seed: 72
