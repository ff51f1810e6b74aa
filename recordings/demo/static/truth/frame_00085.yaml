frame: 85
time_s: 3.4
kind: static
global_scale: 1
occluder: ~
diff: diff_00085.exr
seed: 7
sensor_seed: 92
