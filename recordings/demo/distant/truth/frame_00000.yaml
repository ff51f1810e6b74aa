frame: 0
time_s: 0
kind: distant_occluder
global_scale: 1
occluder: ~
diff: diff_00000.exr
seed: 7
sensor_seed: 7
