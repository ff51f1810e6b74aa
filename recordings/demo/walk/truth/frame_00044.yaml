frame: 44
time_s: 1.76
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [2.5, -1.04032258065, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.84568024764
  azimuth_deg: 337.406387412
  elevation_deg: 17.9076456525
  width_deg: 9.53272177738
  height_deg: 32.8736620628
  in_view: false
seed: 7
sensor_seed: 51
