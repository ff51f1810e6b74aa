frame: 30
time_s: 1.2
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [-2.07536842105, -0.404631578947, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.28834127651
  azimuth_deg: 191.032473241
  elevation_deg: 22.4807516059
  width_deg: 12.2169172093
  height_deg: 39.6125194731
  in_view: false
seed: 7
sensor_seed: 37
