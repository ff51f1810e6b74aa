frame: 12
time_s: 0.48
kind: walking_occluder
global_scale: 1
occluder: ~
seed: 7
sensor_seed: 19
