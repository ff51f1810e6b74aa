frame: 108
time_s: 4.32
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [2.5, 0.508064516129, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.6969899059
  azimuth_deg: 11.4875381653
  elevation_deg: 18.9313948691
  width_deg: 10.1197948311
  height_deg: 34.4492509507
  in_view: false
seed: 7
sensor_seed: 115
