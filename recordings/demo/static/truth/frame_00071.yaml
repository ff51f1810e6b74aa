frame: 71
time_s: 2.84
kind: static
global_scale: 1
occluder: ~
diff: diff_00071.exr
seed: 7
sensor_seed: 78
