frame: 11
time_s: 0.44
kind: static
global_scale: 1
occluder: ~
diff: diff_00011.exr
seed: 7
sensor_seed: 18
