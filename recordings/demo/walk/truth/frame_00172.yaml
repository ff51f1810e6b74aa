frame: 172
time_s: 6.88
kind: walking_occluder
global_scale: 1
occluder: ~
seed: 7
sensor_seed: 179
