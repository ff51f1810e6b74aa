frame: 102
time_s: 4.08
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [2.5, 0.362903225806, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.67344791445
  azimuth_deg: 8.25943797988
  elevation_deg: 19.1045358395
  width_deg: 10.2198111858
  height_deg: 34.7118716411
  in_view: false
seed: 7
sensor_seed: 109
