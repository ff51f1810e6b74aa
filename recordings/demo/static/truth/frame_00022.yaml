frame: 22
time_s: 0.88
kind: static
global_scale: 1
occluder: ~
diff: diff_00022.exr
seed: 7
sensor_seed: 29
