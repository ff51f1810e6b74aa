frame: 83
time_s: 3.32
kind: static
global_scale: 1
occluder: ~
diff: diff_00083.exr
seed: 7
sensor_seed: 90
