frame: 42
time_s: 1.68
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [-1.78105263158, -0.914947368421, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.18515495181
  azimuth_deg: 207.190090843
  elevation_deg: 23.6050168969
  width_deg: 12.903880648
  height_deg: 41.1530384267
  in_view: false
seed: 7
sensor_seed: 49
