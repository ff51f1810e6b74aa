frame: 53
time_s: 2.12
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [-1.51126315789, -1.38273684211, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.22744304235
  azimuth_deg: 222.457090647
  elevation_deg: 23.1305248468
  width_deg: 12.6124936017
  height_deg: 40.5083232059
  in_view: false
seed: 7
sensor_seed: 60
