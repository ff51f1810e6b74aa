frame: 25
time_s: 1
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [-2.198, -0.192, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.37354018293
  azimuth_deg: 184.992237009
  elevation_deg: 21.6322382346
  width_deg: 11.7061059049
  height_deg: 38.419975382
  in_view: false
seed: 7
sensor_seed: 32
