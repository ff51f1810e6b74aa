frame: 97
time_s: 3.88
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [2.5, 0.241935483871, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.65972889189
  azimuth_deg: 5.52754015166
  elevation_deg: 19.2069318425
  width_deg: 10.2790632553
  height_deg: 34.8666627844
  in_view: false
seed: 7
sensor_seed: 104
