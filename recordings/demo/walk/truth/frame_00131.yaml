frame: 131
time_s: 5.24
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [2.5, 1.06451612903, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.85461373726
  azimuth_deg: 23.0646177738
  elevation_deg: 17.8497142093
  width_deg: 9.4997144747
  height_deg: 32.7833383515
  in_view: false
seed: 7
sensor_seed: 138
