frame: 95
time_s: 3.8
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [2.5, 0.193548387097, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.6557646692
  azimuth_deg: 4.42697164748
  elevation_deg: 19.2367289646
  width_deg: 10.2963199031
  height_deg: 34.9116337977
  in_view: false
seed: 7
sensor_seed: 102
