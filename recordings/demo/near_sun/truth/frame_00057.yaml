frame: 57
time_s: 2.28
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [-1.41315789474, -1.55284210526, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.27463378137
  azimuth_deg: 227.696360956
  elevation_deg: 22.6237086209
  width_deg: 12.3036130865
  height_deg: 39.8108952608
  in_view: false
seed: 7
sensor_seed: 64
