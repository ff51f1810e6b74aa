frame: 105
time_s: 4.2
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [2.5, 0.435483870968, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.68426362377
  azimuth_deg: 9.88140612035
  elevation_deg: 19.0245915246
  width_deg: 10.1736038116
  height_deg: 34.5907501403
  in_view: false
seed: 7
sensor_seed: 112
