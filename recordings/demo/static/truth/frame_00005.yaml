frame: 5
time_s: 0.2
kind: static
global_scale: 1
occluder: ~
diff: diff_00005.exr
seed: 7
sensor_seed: 12
