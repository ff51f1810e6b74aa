frame: 4
time_s: 0.16
kind: static
global_scale: 1
occluder: ~
diff: diff_00004.exr
seed: 7
sensor_seed: 11
