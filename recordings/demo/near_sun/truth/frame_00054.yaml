frame: 54
time_s: 2.16
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [-1.48673684211, -1.42526315789, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.23771904111
  azimuth_deg: 223.790638883
  elevation_deg: 23.0181792109
  width_deg: 12.5438168762
  height_deg: 40.3545110434
  in_view: false
seed: 7
sensor_seed: 61
