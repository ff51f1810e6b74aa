frame: 10
time_s: 0.4
kind: static
global_scale: 1
occluder: ~
diff: diff_00010.exr
seed: 7
sensor_seed: 17
