frame: 11
time_s: 0.44
kind: walking_occluder
global_scale: 1
occluder: ~
seed: 7
sensor_seed: 18
