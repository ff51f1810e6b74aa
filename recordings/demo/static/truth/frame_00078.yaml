frame: 78
time_s: 3.12
kind: static
global_scale: 1
occluder: ~
diff: diff_00078.exr
seed: 7
sensor_seed: 85
