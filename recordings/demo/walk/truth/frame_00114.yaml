frame: 114
time_s: 4.56
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [2.5, 0.653225806452, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.72806322401
  azimuth_deg: 14.6434432283
  elevation_deg: 18.7077050516
  width_deg: 9.99089618097
  height_deg: 34.108309787
  in_view: false
seed: 7
sensor_seed: 121
