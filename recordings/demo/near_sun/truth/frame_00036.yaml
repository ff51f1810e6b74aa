frame: 36
time_s: 1.44
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [-1.92821052632, -0.659789473684, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.21786901854
  azimuth_deg: 198.889771664
  elevation_deg: 23.2362185915
  width_deg: 12.6772133011
  height_deg: 40.6526209145
  in_view: false
seed: 7
sensor_seed: 43
