frame: 55
time_s: 2.2
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [-1.46221052632, -1.46778947368, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.2490199115
  azimuth_deg: 225.109095479
  elevation_deg: 22.8959205386
  width_deg: 12.4692153272
  height_deg: 40.1866189122
  in_view: false
seed: 7
sensor_seed: 62
