frame: 25
time_s: 1
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [2.5, -1.5, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 3.04394891547
  azimuth_deg: 329.036243468
  elevation_deg: 16.7056844829
  width_deg: 8.8523327251
  height_deg: 30.9740791043
  in_view: false
seed: 7
sensor_seed: 32
