frame: 94
time_s: 3.76
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [2.5, 0.16935483871, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.65411116222
  azimuth_deg: 3.87540619549
  elevation_deg: 19.2491854762
  width_deg: 10.3035358686
  height_deg: 34.9304239085
  in_view: false
seed: 7
sensor_seed: 101
