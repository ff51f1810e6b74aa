frame: 154
time_s: 6.16
kind: walking_occluder
global_scale: 1
occluder: ~
seed: 7
sensor_seed: 161
