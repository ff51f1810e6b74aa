frame: 72
time_s: 2.88
kind: walking_occluder
global_scale: 1
occluder: ~
seed: 7
sensor_seed: 79
