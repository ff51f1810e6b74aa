frame: 50
time_s: 2
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [-1.58484210526, -1.25515789474, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.20290055139
  azimuth_deg: 218.378400723
  elevation_deg: 23.4034771683
  width_deg: 12.7798493946
  height_deg: 40.8801645297
  in_view: false
seed: 7
sensor_seed: 57
