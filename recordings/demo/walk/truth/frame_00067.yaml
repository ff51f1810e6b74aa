frame: 67
time_s: 2.68
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [2.5, -0.483870967742, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.69253711459
  azimuth_deg: 349.045937357
  elevation_deg: 18.9638972751
  width_deg: 10.138553666
  height_deg: 34.4986355156
  in_view: false
seed: 7
sensor_seed: 74
