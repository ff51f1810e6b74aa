frame: 151
time_s: 6.04
kind: walking_occluder
global_scale: 1
occluder: ~
seed: 7
sensor_seed: 158
