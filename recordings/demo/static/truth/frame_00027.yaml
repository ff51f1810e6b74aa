frame: 27
time_s: 1.08
kind: static
global_scale: 1
occluder: ~
diff: diff_00027.exr
seed: 7
sensor_seed: 34
