frame: 121
time_s: 4.84
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [2.5, 0.822580645161, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.77349308955
  azimuth_deg: 18.2128732702
  elevation_deg: 18.3901939527
  width_deg: 9.80853891605
  height_deg: 33.6211766442
  in_view: false
seed: 7
sensor_seed: 128
