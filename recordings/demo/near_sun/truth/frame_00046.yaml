frame: 46
time_s: 1.84
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [-1.68294736842, -1.08505263158, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.18524050351
  azimuth_deg: 212.811233566
  elevation_deg: 23.6040366727
  width_deg: 12.9032764431
  height_deg: 41.1517147046
  in_view: false
seed: 7
sensor_seed: 53
