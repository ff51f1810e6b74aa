frame: 88
time_s: 3.52
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [2.5, 0.0241935483871, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.64881300355
  azimuth_deg: 0.554457977261
  elevation_deg: 19.2892097207
  width_deg: 10.3267293179
  height_deg: 34.9907598238
  in_view: false
seed: 7
sensor_seed: 95
