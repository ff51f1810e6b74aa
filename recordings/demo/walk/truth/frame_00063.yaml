frame: 63
time_s: 2.52
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [2.5, -0.58064516129, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.71159986048
  azimuth_deg: 346.924418901
  elevation_deg: 18.8255454381
  width_deg: 10.0587559805
  height_deg: 34.2881501253
  in_view: false
seed: 7
sensor_seed: 70
