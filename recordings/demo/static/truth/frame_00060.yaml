frame: 60
time_s: 2.4
kind: static
global_scale: 1
occluder: ~
diff: diff_00060.exr
seed: 7
sensor_seed: 67
