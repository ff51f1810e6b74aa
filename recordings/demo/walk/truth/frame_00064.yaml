frame: 64
time_s: 2.56
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [2.5, -0.556451612903, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.70652238075
  azimuth_deg: 347.451624061
  elevation_deg: 18.8621947572
  width_deg: 10.0798810292
  height_deg: 34.3439767816
  in_view: false
seed: 7
sensor_seed: 71
