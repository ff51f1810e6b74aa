frame: 83
time_s: 3.32
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [2.5, -0.0967741935484, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.65046981581
  azimuth_deg: 357.783205659
  elevation_deg: 19.2766753032
  width_deg: 10.3194645469
  height_deg: 34.9718707737
  in_view: false
seed: 7
sensor_seed: 90
