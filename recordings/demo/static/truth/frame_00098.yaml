frame: 98
time_s: 3.92
kind: static
global_scale: 1
occluder: ~
diff: diff_00098.exr
seed: 7
sensor_seed: 105
