frame: 51
time_s: 2.04
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [-1.56031578947, -1.29768421053, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.21002141916
  azimuth_deg: 219.74963678
  elevation_deg: 23.3235993506
  width_deg: 12.7307998837
  height_deg: 40.7716192742
  in_view: false
seed: 7
sensor_seed: 58
