frame: 90
time_s: 3.6
kind: static
global_scale: 1
occluder: ~
diff: diff_00090.exr
seed: 7
sensor_seed: 97
