frame: 21
time_s: 0.84
kind: static
global_scale: 1
occluder: ~
diff: diff_00021.exr
seed: 7
sensor_seed: 28
