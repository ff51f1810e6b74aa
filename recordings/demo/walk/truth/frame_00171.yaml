frame: 171
time_s: 6.84
kind: walking_occluder
global_scale: 1
occluder: ~
seed: 7
sensor_seed: 178
