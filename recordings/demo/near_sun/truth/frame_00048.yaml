frame: 48
time_s: 1.92
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [-1.63389473684, -1.17010526316, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.19189035719
  azimuth_deg: 215.608148837
  elevation_deg: 23.5281011394
  width_deg: 12.8564986936
  height_deg: 41.0490668691
  in_view: false
seed: 7
sensor_seed: 55
