frame: 29
time_s: 1.16
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [2.5, -1.40322580645, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.99744352138
  azimuth_deg: 330.694924143
  elevation_deg: 16.9726645859
  width_deg: 9.00267095085
  height_deg: 31.4006483911
  in_view: false
seed: 7
sensor_seed: 36
