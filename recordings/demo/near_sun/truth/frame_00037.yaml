frame: 37
time_s: 1.48
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [-1.90368421053, -0.702315789474, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.2097253317
  azimuth_deg: 200.250254478
  elevation_deg: 23.3269094772
  width_deg: 12.7328312701
  height_deg: 40.7761218373
  in_view: false
seed: 7
sensor_seed: 44
