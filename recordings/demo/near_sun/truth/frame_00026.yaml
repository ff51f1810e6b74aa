frame: 26
time_s: 1.04
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [-2.17347368421, -0.234526315789, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.3547007132
  azimuth_deg: 186.158610494
  elevation_deg: 21.814149484
  width_deg: 11.8150843115
  height_deg: 38.6778277578
  in_view: false
seed: 7
sensor_seed: 33
