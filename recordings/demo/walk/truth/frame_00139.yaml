frame: 139
time_s: 5.56
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [2.5, 1.25806451613, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.93229454979
  azimuth_deg: 26.7127203849
  elevation_deg: 17.3615964237
  width_deg: 9.22247760602
  height_deg: 32.0173353581
  in_view: false
seed: 7
sensor_seed: 146
