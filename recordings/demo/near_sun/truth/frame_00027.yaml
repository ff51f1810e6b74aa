frame: 27
time_s: 1.08
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [-2.14894736842, -0.277052631579, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.33674088271
  azimuth_deg: 187.346323787
  elevation_deg: 21.9905186222
  width_deg: 11.9210176133
  height_deg: 38.9266830119
  in_view: false
seed: 7
sensor_seed: 34
