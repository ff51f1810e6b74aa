frame: 25
time_s: 1
kind: static
global_scale: 1
occluder: ~
diff: diff_00025.exr
seed: 7
sensor_seed: 32
