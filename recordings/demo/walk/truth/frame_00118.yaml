frame: 118
time_s: 4.72
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [2.5, 0.75, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.75283944319
  azimuth_deg: 16.699244234
  elevation_deg: 18.533170863
  width_deg: 9.89056833441
  height_deg: 33.8409990264
  in_view: false
seed: 7
sensor_seed: 125
