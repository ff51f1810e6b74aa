frame: 48
time_s: 1.92
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [2.5, -0.943548387097, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.81174475349
  azimuth_deg: 339.32252272
  elevation_deg: 18.1312420155
  width_deg: 9.66032975521
  height_deg: 33.2211113952
  in_view: false
seed: 7
sensor_seed: 55
