frame: 5
time_s: 0.2
kind: walking_occluder
global_scale: 1
occluder: ~
seed: 7
sensor_seed: 12
