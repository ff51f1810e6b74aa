frame: 62
time_s: 2.48
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [2.5, -0.604838709677, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.7168832998
  azimuth_deg: 346.399457483
  elevation_deg: 18.7875633666
  width_deg: 10.0368728007
  height_deg: 34.2302406929
  in_view: false
seed: 7
sensor_seed: 69
