frame: 68
time_s: 2.72
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [2.5, -0.459677419355, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.68829468806
  azimuth_deg: 349.581342541
  elevation_deg: 18.994970243
  width_deg: 10.1564945915
  height_deg: 34.5458115088
  in_view: false
seed: 7
sensor_seed: 75
