frame: 148
time_s: 5.92
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [2.5, 1.47580645161, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 3.03209988005
  azimuth_deg: 30.5543129575
  elevation_deg: 16.7728950054
  width_deg: 8.89013808458
  height_deg: 31.0817139422
  in_view: false
seed: 7
sensor_seed: 155
