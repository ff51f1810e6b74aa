frame: 33
time_s: 1.32
kind: static
global_scale: 1
occluder: ~
diff: diff_00033.exr
seed: 7
sensor_seed: 40
