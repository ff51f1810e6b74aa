frame: 56
time_s: 2.24
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [-1.43768421053, -1.51031578947, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.26133028838
  azimuth_deg: 226.411343697
  elevation_deg: 22.7642543356
  width_deg: 12.3890294834
  height_deg: 40.0052143623
  in_view: false
seed: 7
sensor_seed: 63
