frame: 62
time_s: 2.48
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [-1.29052631579, -1.76547368421, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.35541514417
  azimuth_deg: 233.833935461
  elevation_deg: 21.8071937197
  width_deg: 11.8109120143
  height_deg: 38.6679902236
  in_view: false
seed: 7
sensor_seed: 69
