frame: 46
time_s: 1.84
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [2.5, -0.991935483871, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.82834951945
  azimuth_deg: 338.35809951
  elevation_deg: 18.0211296042
  width_deg: 9.59744586531
  height_deg: 33.050238642
  in_view: false
seed: 7
sensor_seed: 53
