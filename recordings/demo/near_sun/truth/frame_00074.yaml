frame: 74
time_s: 2.96
kind: walking_occluder
global_scale: 1
occluder: ~
seed: 7
sensor_seed: 81
