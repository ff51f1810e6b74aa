frame: 41
time_s: 1.64
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [-1.80557894737, -0.872421052632, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.18788912613
  azimuth_deg: 205.788940862
  elevation_deg: 23.5737311343
  width_deg: 12.8846009037
  height_deg: 41.1107726449
  in_view: false
seed: 7
sensor_seed: 48
