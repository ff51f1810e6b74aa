frame: 74
time_s: 2.96
kind: static
global_scale: 1
occluder: ~
diff: diff_00074.exr
seed: 7
sensor_seed: 81
