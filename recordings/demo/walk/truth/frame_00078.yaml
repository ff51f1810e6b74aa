frame: 78
time_s: 3.12
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [2.5, -0.217741935484, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.65763740011
  azimuth_deg: 355.022283802
  elevation_deg: 19.2226408116
  width_deg: 10.2881601082
  height_deg: 34.8903754941
  in_view: false
seed: 7
sensor_seed: 85
