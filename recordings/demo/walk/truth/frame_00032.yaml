frame: 32
time_s: 1.28
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [2.5, -1.33064516129, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.96415950065
  azimuth_deg: 331.975499468
  elevation_deg: 17.1691283441
  width_deg: 9.11358393868
  height_deg: 31.7128614932
  in_view: false
seed: 7
sensor_seed: 39
