frame: 60
time_s: 2.4
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [2.5, -0.653225806452, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.72806322401
  azimuth_deg: 345.356556772
  elevation_deg: 18.7077050516
  width_deg: 9.99089618097
  height_deg: 34.108309787
  in_view: false
seed: 7
sensor_seed: 67
