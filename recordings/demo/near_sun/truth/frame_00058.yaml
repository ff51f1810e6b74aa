frame: 58
time_s: 2.32
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [-1.38863157895, -1.59536842105, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.28891307413
  azimuth_deg: 228.963220783
  elevation_deg: 22.4748286582
  width_deg: 12.2133292757
  height_deg: 39.6042846811
  in_view: false
seed: 7
sensor_seed: 65
