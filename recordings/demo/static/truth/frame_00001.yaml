frame: 1
time_s: 0.04
kind: static
global_scale: 1
occluder: ~
diff: diff_00001.exr
seed: 7
sensor_seed: 8
