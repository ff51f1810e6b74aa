frame: 122
time_s: 4.88
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [2.5, 0.846774193548, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.78076455941
  azimuth_deg: 18.7117378751
  elevation_deg: 18.3403898977
  width_deg: 9.7799982781
  height_deg: 33.5444260333
  in_view: false
seed: 7
sensor_seed: 129
