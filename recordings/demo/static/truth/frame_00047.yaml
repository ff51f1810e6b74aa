frame: 47
time_s: 1.88
kind: static
global_scale: 1
occluder: ~
diff: diff_00047.exr
seed: 7
sensor_seed: 54
