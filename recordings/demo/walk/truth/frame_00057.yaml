frame: 57
time_s: 2.28
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [2.5, -0.725806451613, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.74634666515
  azimuth_deg: 343.810793743
  elevation_deg: 18.5785870197
  width_deg: 9.91665445944
  height_deg: 33.9106658697
  in_view: false
seed: 7
sensor_seed: 64
