frame: 42
time_s: 1.68
kind: static
global_scale: 1
occluder: ~
diff: diff_00042.exr
seed: 7
sensor_seed: 49
