frame: 36
time_s: 1.44
kind: static
global_scale: 1
occluder: ~
diff: diff_00036.exr
seed: 7
sensor_seed: 43
