frame: 33
time_s: 1.32
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [2.5, -1.3064516129, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.95337786557
  azimuth_deg: 332.409302747
  elevation_deg: 17.2337634111
  width_deg: 9.15012659392
  height_deg: 31.8152640164
  in_view: false
seed: 7
sensor_seed: 40
