frame: 40
time_s: 1.6
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [-1.83010526316, -0.829894736842, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.1917197696
  azimuth_deg: 204.392785872
  elevation_deg: 23.5300427957
  width_deg: 12.8576940912
  height_deg: 41.0516940728
  in_view: false
seed: 7
sensor_seed: 47
