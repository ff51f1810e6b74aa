frame: 9
time_s: 0.36
kind: walking_occluder
global_scale: 1
occluder: ~
seed: 7
sensor_seed: 16
