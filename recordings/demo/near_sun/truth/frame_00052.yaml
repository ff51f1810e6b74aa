frame: 52
time_s: 2.08
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [-1.53578947368, -1.34021052632, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.21820615866
  azimuth_deg: 221.109658506
  elevation_deg: 23.2324797629
  width_deg: 12.6749220798
  height_deg: 40.647523232
  in_view: false
seed: 7
sensor_seed: 59
