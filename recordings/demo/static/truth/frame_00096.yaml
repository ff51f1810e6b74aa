frame: 96
time_s: 3.84
kind: static
global_scale: 1
occluder: ~
diff: diff_00096.exr
seed: 7
sensor_seed: 103
