frame: 90
time_s: 3.6
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [2.5, 0.0725806451613, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.64969676568
  azimuth_deg: 1.66295874134
  elevation_deg: 19.2825216526
  width_deg: 10.3228528648
  height_deg: 34.9806817991
  in_view: false
seed: 7
sensor_seed: 97
