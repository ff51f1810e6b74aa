frame: 34
time_s: 1.36
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [-1.97726315789, -0.574736842105, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.23730128352
  azimuth_deg: 196.207716748
  elevation_deg: 23.0227245339
  width_deg: 12.5465931131
  height_deg: 40.3607427077
  in_view: false
seed: 7
sensor_seed: 41
