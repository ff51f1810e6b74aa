frame: 31
time_s: 1.24
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [-2.05084210526, -0.447157894737, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.27409949728
  azimuth_deg: 192.300053399
  elevation_deg: 22.6293186496
  width_deg: 12.307019086
  height_deg: 39.8186651996
  in_view: false
seed: 7
sensor_seed: 38
