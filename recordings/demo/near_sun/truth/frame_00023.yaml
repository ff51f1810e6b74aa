frame: 23
time_s: 0.92
kind: walking_occluder
global_scale: 1
occluder: ~
seed: 7
sensor_seed: 30
