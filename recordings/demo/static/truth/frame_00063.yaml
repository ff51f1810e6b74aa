frame: 63
time_s: 2.52
kind: static
global_scale: 1
occluder: ~
diff: diff_00063.exr
seed: 7
sensor_seed: 70
