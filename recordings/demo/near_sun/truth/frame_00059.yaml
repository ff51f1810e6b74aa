frame: 59
time_s: 2.36
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [-1.36410526316, -1.63789473684, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.30415002505
  azimuth_deg: 230.211093609
  elevation_deg: 22.3181718175
  width_deg: 12.1185469174
  height_deg: 39.3860258243
  in_view: false
seed: 7
sensor_seed: 66
