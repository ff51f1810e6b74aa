frame: 65
time_s: 2.6
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [2.5, -0.532258064516, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.70165202186
  azimuth_deg: 347.980997545
  elevation_deg: 18.8974860863
  width_deg: 10.1002323709
  height_deg: 34.3976877171
  in_view: false
seed: 7
sensor_seed: 72
