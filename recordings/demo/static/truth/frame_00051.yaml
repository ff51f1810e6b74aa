frame: 51
time_s: 2.04
kind: static
global_scale: 1
occluder: ~
diff: diff_00051.exr
seed: 7
sensor_seed: 58
