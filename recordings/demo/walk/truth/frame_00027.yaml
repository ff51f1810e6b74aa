frame: 27
time_s: 1.08
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [2.5, -1.45161290323, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 3.02039815601
  azimuth_deg: 329.858614448
  elevation_deg: 16.8398110867
  width_deg: 8.92780535417
  height_deg: 31.1887109986
  in_view: false
seed: 7
sensor_seed: 34
