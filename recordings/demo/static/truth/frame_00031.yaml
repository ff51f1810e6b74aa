frame: 31
time_s: 1.24
kind: static
global_scale: 1
occluder: ~
diff: diff_00031.exr
seed: 7
sensor_seed: 38
