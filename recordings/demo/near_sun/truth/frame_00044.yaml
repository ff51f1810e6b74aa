frame: 44
time_s: 1.76
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [-1.732, -1, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.18299083828
  azimuth_deg: 210.000727781
  elevation_deg: 23.6298406191
  width_deg: 12.9191849902
  height_deg: 41.1865498565
  in_view: false
seed: 7
sensor_seed: 51
