frame: 140
time_s: 5.6
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [2.5, 1.28225806452, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.94275563784
  azimuth_deg: 27.1534338772
  elevation_deg: 17.2979283777
  width_deg: 9.18642969744
  height_deg: 31.9167683075
  in_view: false
seed: 7
sensor_seed: 147
