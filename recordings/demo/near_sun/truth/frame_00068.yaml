frame: 68
time_s: 2.72
kind: walking_occluder
global_scale: 1
occluder: ~
seed: 7
sensor_seed: 75
