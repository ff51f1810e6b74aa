frame: 36
time_s: 1.44
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [2.5, -1.23387096774, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.92199633214
  azimuth_deg: 333.731431452
  elevation_deg: 17.4247403412
  width_deg: 9.25825441226
  height_deg: 32.1169257805
  in_view: false
seed: 7
sensor_seed: 43
