frame: 55
time_s: 2.2
kind: static
global_scale: 1
occluder: ~
diff: diff_00055.exr
seed: 7
sensor_seed: 62
