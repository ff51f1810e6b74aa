frame: 116
time_s: 4.64
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [2.5, 0.701612903226, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.74005212833
  azimuth_deg: 15.6765183633
  elevation_deg: 18.6228336169
  width_deg: 9.94208267999
  height_deg: 33.9784649218
  in_view: false
seed: 7
sensor_seed: 123
