frame: 110
time_s: 4.4
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [2.5, 0.556451612903, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.70652238075
  azimuth_deg: 12.5483759391
  elevation_deg: 18.8621947572
  width_deg: 10.0798810292
  height_deg: 34.3439767816
  in_view: false
seed: 7
sensor_seed: 117
