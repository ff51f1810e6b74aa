frame: 66
time_s: 2.64
kind: static
global_scale: 1
occluder: ~
diff: diff_00066.exr
seed: 7
sensor_seed: 73
