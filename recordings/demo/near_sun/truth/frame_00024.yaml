frame: 24
time_s: 0.96
kind: walking_occluder
global_scale: 1
occluder: ~
seed: 7
sensor_seed: 31
