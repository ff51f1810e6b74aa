frame: 63
time_s: 2.52
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [-1.266, -1.808, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.37428831442
  azimuth_deg: 234.999473265
  elevation_deg: 21.6250786786
  width_deg: 11.7018226416
  height_deg: 38.4098024862
  in_view: false
seed: 7
sensor_seed: 70
