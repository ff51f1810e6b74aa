frame: 97
time_s: 3.88
kind: static
global_scale: 1
occluder: ~
diff: diff_00097.exr
seed: 7
sensor_seed: 104
