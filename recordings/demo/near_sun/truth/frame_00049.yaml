frame: 49
time_s: 1.96
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [-1.60936842105, -1.21263157895, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.19685390068
  azimuth_deg: 216.99739964
  elevation_deg: 23.4717497665
  width_deg: 12.8218214432
  height_deg: 40.9727616671
  in_view: false
seed: 7
sensor_seed: 56
