frame: 50
time_s: 2
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [2.5, -0.895161290323, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.7958788843
  azimuth_deg: 340.299356112
  elevation_deg: 18.2377423352
  width_deg: 9.72122893771
  height_deg: 33.3859499093
  in_view: false
seed: 7
sensor_seed: 57
