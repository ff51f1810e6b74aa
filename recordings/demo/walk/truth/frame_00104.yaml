frame: 104
time_s: 4.16
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [2.5, 0.411290322581, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.68044487529
  azimuth_deg: 9.34239401161
  elevation_deg: 19.0527397266
  width_deg: 10.1898680465
  height_deg: 34.63342378
  in_view: false
seed: 7
sensor_seed: 111
