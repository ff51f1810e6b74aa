frame: 137
time_s: 5.48
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [2.5, 1.20967741935, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.91186271292
  azimuth_deg: 25.8209919742
  elevation_deg: 17.4873325527
  width_deg: 9.29374395446
  height_deg: 32.2154998353
  in_view: false
seed: 7
sensor_seed: 144
