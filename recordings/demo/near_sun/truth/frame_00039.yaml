frame: 39
time_s: 1.56
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [-1.85463157895, -0.787368421053, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.19664114595
  azimuth_deg: 203.003246437
  elevation_deg: 23.4741594653
  width_deg: 12.8233036818
  height_deg: 40.976026914
  in_view: false
seed: 7
sensor_seed: 46
