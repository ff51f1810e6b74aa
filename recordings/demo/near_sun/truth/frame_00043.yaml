frame: 43
time_s: 1.72
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [-1.75652631579, -0.957473684211, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.1835213656
  azimuth_deg: 208.594579795
  elevation_deg: 23.623750154
  width_deg: 12.9154295333
  height_deg: 41.1783298728
  in_view: false
seed: 7
sensor_seed: 50
