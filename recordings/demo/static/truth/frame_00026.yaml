frame: 26
time_s: 1.04
kind: static
global_scale: 1
occluder: ~
diff: diff_00026.exr
seed: 7
sensor_seed: 33
