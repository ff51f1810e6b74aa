frame: 71
time_s: 2.84
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [2.5, -0.387096774194, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.67683935129
  azimuth_deg: 351.198291677
  elevation_deg: 19.0793943519
  width_deg: 10.2052745599
  height_deg: 34.6738060045
  in_view: false
seed: 7
sensor_seed: 78
