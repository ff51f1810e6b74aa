frame: 38
time_s: 1.52
kind: static
global_scale: 1
occluder: ~
diff: diff_00038.exr
seed: 7
sensor_seed: 45
