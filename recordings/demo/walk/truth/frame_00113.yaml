frame: 113
time_s: 4.52
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [2.5, 0.629032258065, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.72237149957
  azimuth_deg: 14.1231869209
  elevation_deg: 18.7482744163
  width_deg: 10.0142474375
  height_deg: 34.1702823412
  in_view: false
seed: 7
sensor_seed: 120
