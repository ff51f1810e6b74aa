frame: 35
time_s: 1.4
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [-1.95273684211, -0.617263157895, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.22706532922
  azimuth_deg: 197.541826562
  elevation_deg: 23.1346758697
  width_deg: 12.6150334039
  height_deg: 40.5139978089
  in_view: false
seed: 7
sensor_seed: 42
