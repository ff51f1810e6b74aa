frame: 41
time_s: 1.64
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [2.5, -1.11290322581, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.87300863034
  azimuth_deg: 336.003222711
  elevation_deg: 17.7316209605
  width_deg: 9.43249797705
  height_deg: 32.5988269469
  in_view: false
seed: 7
sensor_seed: 48
