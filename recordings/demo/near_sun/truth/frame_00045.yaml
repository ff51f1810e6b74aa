frame: 45
time_s: 1.8
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [-1.70747368421, -1.04252631579, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.18356417386
  azimuth_deg: 211.406842919
  elevation_deg: 23.6232588556
  width_deg: 12.9151266083
  height_deg: 41.1776667362
  in_view: false
seed: 7
sensor_seed: 52
