frame: 93
time_s: 3.72
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [2.5, 0.145161290323, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.65267728912
  azimuth_deg: 3.32312044514
  elevation_deg: 19.2600007393
  width_deg: 10.3098019929
  height_deg: 34.9467336013
  in_view: false
seed: 7
sensor_seed: 100
