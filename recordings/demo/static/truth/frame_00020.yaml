frame: 20
time_s: 0.8
kind: static
global_scale: 1
occluder: ~
diff: diff_00020.exr
seed: 7
sensor_seed: 27
