frame: 99
time_s: 3.96
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [2.5, 0.290322580645, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.66456604362
  azimuth_deg: 6.62403263452
  elevation_deg: 19.1707007091
  width_deg: 10.2580891626
  height_deg: 34.8119369504
  in_view: false
seed: 7
sensor_seed: 106
