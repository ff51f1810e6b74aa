frame: 31
time_s: 1.24
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [2.5, -1.35483870968, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.97509881
  azimuth_deg: 331.545164522
  elevation_deg: 17.1040495923
  width_deg: 9.07681710186
  height_deg: 31.6095993409
  in_view: false
seed: 7
sensor_seed: 38
