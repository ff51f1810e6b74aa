frame: 74
time_s: 2.96
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [2.5, -0.314516129032, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.66731051725
  azimuth_deg: 352.829492768
  elevation_deg: 19.1502060688
  width_deg: 10.2462291146
  height_deg: 34.7809589707
  in_view: false
seed: 7
sensor_seed: 81
