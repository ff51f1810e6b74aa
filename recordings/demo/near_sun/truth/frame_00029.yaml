frame: 29
time_s: 1.16
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [-2.09989473684, -0.362105263158, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.30354143167
  azimuth_deg: 189.783849715
  elevation_deg: 22.3243859017
  width_deg: 12.1223024146
  height_deg: 39.3947002087
  in_view: false
seed: 7
sensor_seed: 36
