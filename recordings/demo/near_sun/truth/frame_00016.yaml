frame: 16
time_s: 0.64
kind: walking_occluder
global_scale: 1
occluder: ~
seed: 7
sensor_seed: 23
