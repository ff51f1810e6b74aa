frame: 44
time_s: 1.76
kind: static
global_scale: 1
occluder: ~
diff: diff_00044.exr
seed: 7
sensor_seed: 51
