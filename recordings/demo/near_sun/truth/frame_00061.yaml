frame: 61
time_s: 2.44
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [-1.31505263158, -1.72294736842, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.33742081324
  azimuth_deg: 232.647041886
  elevation_deg: 21.9837881958
  width_deg: 11.9169700826
  height_deg: 38.9172070292
  in_view: false
seed: 7
sensor_seed: 68
