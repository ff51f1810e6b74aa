frame: 47
time_s: 1.88
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [-1.65842105263, -1.12757894737, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.18801729206
  azimuth_deg: 214.212220491
  elevation_deg: 23.5722666982
  width_deg: 12.8836986841
  height_deg: 41.1087934112
  in_view: false
seed: 7
sensor_seed: 54
