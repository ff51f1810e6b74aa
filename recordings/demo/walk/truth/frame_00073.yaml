frame: 73
time_s: 2.92
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [2.5, -0.338709677419, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.67027138051
  azimuth_deg: 352.284326436
  elevation_deg: 19.1281456033
  width_deg: 10.2334663539
  height_deg: 34.7475968111
  in_view: false
seed: 7
sensor_seed: 80
