frame: 144
time_s: 5.76
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [2.5, 1.37903225806, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.9861940608
  azimuth_deg: 28.88169555
  elevation_deg: 17.0385531519
  width_deg: 9.0398411724
  height_deg: 31.5055157332
  in_view: false
seed: 7
sensor_seed: 151
