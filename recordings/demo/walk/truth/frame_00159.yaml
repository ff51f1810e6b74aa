frame: 159
time_s: 6.36
kind: walking_occluder
global_scale: 1
occluder: ~
seed: 7
sensor_seed: 166
