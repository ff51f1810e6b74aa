frame: 16
time_s: 0.64
kind: static
global_scale: 1
occluder: ~
diff: diff_00016.exr
seed: 7
sensor_seed: 23
