frame: 64
time_s: 2.56
kind: walking_occluder
global_scale: 1
occluder: ~
seed: 7
sensor_seed: 71
