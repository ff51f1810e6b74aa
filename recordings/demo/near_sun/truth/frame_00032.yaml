frame: 32
time_s: 1.28
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [-2.02631578947, -0.489684210526, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.26083420549
  azimuth_deg: 193.585756861
  elevation_deg: 22.7695300388
  width_deg: 12.3922393346
  height_deg: 40.0124948741
  in_view: false
seed: 7
sensor_seed: 39
