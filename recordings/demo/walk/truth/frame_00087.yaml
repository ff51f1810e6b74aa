frame: 87
time_s: 3.48
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [2.5, 0, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.64870251255
  azimuth_deg: 0
  elevation_deg: 19.2900462192
  width_deg: 10.3272141817
  height_deg: 34.9920201986
  in_view: false
seed: 7
sensor_seed: 94
