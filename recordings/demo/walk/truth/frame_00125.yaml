frame: 125
time_s: 5
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [2.5, 0.91935483871, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.80371865911
  azimuth_deg: 20.1905916245
  elevation_deg: 18.1849587395
  width_deg: 9.69103649971
  height_deg: 33.3043055121
  in_view: false
seed: 7
sensor_seed: 132
