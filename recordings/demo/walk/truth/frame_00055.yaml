frame: 55
time_s: 2.2
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [2.5, -0.774193548387, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.75952906315
  azimuth_deg: 342.793427412
  elevation_deg: 18.4866138831
  width_deg: 9.86384186276
  height_deg: 33.7695026154
  in_view: false
seed: 7
sensor_seed: 62
