frame: 8
time_s: 0.32
kind: static
global_scale: 1
occluder: ~
diff: diff_00008.exr
seed: 7
sensor_seed: 15
