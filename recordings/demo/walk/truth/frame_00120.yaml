frame: 120
time_s: 4.8
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [2.5, 0.798387096774, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.76641409704
  azimuth_deg: 17.7111339448
  elevation_deg: 18.4389451358
  width_deg: 9.83649276896
  height_deg: 33.6962154028
  in_view: false
seed: 7
sensor_seed: 127
