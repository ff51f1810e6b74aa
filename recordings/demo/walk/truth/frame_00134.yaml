frame: 134
time_s: 5.36
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [2.5, 1.13709677419, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.88246666483
  azimuth_deg: 24.4578784204
  elevation_deg: 17.6715180413
  width_deg: 9.39832379778
  height_deg: 32.5047217438
  in_view: false
seed: 7
sensor_seed: 141
