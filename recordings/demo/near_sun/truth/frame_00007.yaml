frame: 7
time_s: 0.28
kind: walking_occluder
global_scale: 1
occluder: ~
seed: 7
sensor_seed: 14
