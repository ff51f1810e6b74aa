frame: 39
time_s: 1.56
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [2.5, -1.16129032258, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.89209616253
  azimuth_deg: 335.084371492
  elevation_deg: 17.6107498146
  width_deg: 9.36379539392
  height_deg: 32.4094383013
  in_view: false
seed: 7
sensor_seed: 46
