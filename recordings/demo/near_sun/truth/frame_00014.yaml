frame: 14
time_s: 0.56
kind: walking_occluder
global_scale: 1
occluder: ~
seed: 7
sensor_seed: 21
