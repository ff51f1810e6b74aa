frame: 33
time_s: 1.32
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [-2.00178947368, -0.532210526316, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.24856268342
  azimuth_deg: 194.888653403
  elevation_deg: 22.9008410818
  width_deg: 12.4722151106
  height_deg: 40.1933863056
  in_view: false
seed: 7
sensor_seed: 40
