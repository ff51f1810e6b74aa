frame: 76
time_s: 3.04
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [2.5, -0.266129032258, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.66203862891
  azimuth_deg: 353.923655179
  elevation_deg: 19.1896140781
  width_deg: 10.2690368595
  height_deg: 34.8405109922
  in_view: false
seed: 7
sensor_seed: 83
