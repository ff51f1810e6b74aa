frame: 61
time_s: 2.44
kind: static
global_scale: 1
occluder: ~
diff: diff_00061.exr
seed: 7
sensor_seed: 68
