frame: 59
time_s: 2.36
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [2.5, -0.677419354839, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.73395720199
  azimuth_deg: 344.838757422
  elevation_deg: 18.665882282
  width_deg: 9.96683563337
  height_deg: 34.0443585543
  in_view: false
seed: 7
sensor_seed: 66
