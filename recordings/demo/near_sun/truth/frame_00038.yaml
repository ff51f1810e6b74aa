frame: 38
time_s: 1.52
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [-1.87915789474, -0.744842105263, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.20264594411
  azimuth_deg: 201.621896743
  elevation_deg: 23.406343665
  width_deg: 12.7816107289
  height_deg: 40.8840556133
  in_view: false
seed: 7
sensor_seed: 45
