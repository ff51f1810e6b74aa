frame: 129
time_s: 5.16
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [2.5, 1.01612903226, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.83692495674
  azimuth_deg: 22.1193628236
  elevation_deg: 17.9647940725
  width_deg: 9.56530485814
  height_deg: 32.9626426318
  in_view: false
seed: 7
sensor_seed: 136
