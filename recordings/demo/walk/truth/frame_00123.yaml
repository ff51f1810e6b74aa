frame: 123
time_s: 4.92
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [2.5, 0.870967741935, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.78822700071
  azimuth_deg: 19.2076774152
  elevation_deg: 18.2895627245
  width_deg: 9.75088891331
  height_deg: 33.46600365
  in_view: false
seed: 7
sensor_seed: 130
