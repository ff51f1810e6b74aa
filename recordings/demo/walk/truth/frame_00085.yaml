frame: 85
time_s: 3.4
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [2.5, -0.0483870967742, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.6491444489
  azimuth_deg: 358.891187872
  elevation_deg: 19.2867008787
  width_deg: 10.3252751363
  height_deg: 34.9869795285
  in_view: false
seed: 7
sensor_seed: 92
