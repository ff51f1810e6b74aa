frame: 82
time_s: 3.28
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [2.5, -0.120967741935, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.65146340623
  azimuth_deg: 357.229784203
  elevation_deg: 19.2691663855
  width_deg: 10.3151130369
  height_deg: 34.9605522354
  in_view: false
seed: 7
sensor_seed: 89
