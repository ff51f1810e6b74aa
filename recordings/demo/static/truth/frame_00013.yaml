frame: 13
time_s: 0.52
kind: static
global_scale: 1
occluder: ~
diff: diff_00013.exr
seed: 7
sensor_seed: 20
