frame: 42
time_s: 1.68
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [2.5, -1.08870967742, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.86372375793
  azimuth_deg: 336.467651439
  elevation_deg: 17.7910294635
  width_deg: 9.46630067881
  height_deg: 32.6917128784
  in_view: false
seed: 7
sensor_seed: 49
