frame: 28
time_s: 1.12
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [-2.12442105263, -0.319578947368, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.31968112301
  azimuth_deg: 188.554919488
  elevation_deg: 22.1607858918
  width_deg: 12.023545799
  height_deg: 39.1658652621
  in_view: false
seed: 7
sensor_seed: 35
