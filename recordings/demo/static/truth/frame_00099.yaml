frame: 99
time_s: 3.96
kind: static
global_scale: 1
occluder: ~
diff: diff_00099.exr
seed: 7
sensor_seed: 106
