frame: 60
time_s: 2.4
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [-1.33957894737, -1.68042105263, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.32032576815
  azimuth_deg: 231.439246497
  elevation_deg: 22.1543026433
  width_deg: 12.019637134
  height_deg: 39.1567770428
  in_view: false
seed: 7
sensor_seed: 67
