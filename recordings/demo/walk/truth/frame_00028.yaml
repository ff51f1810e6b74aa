frame: 28
time_s: 1.12
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [2.5, -1.42741935484, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 3.00884546206
  azimuth_deg: 330.275026895
  elevation_deg: 16.9064090109
  width_deg: 8.96532094298
  height_deg: 31.2950345618
  in_view: false
seed: 7
sensor_seed: 35
