frame: 136
time_s: 5.44
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [2.5, 1.18548387097, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.9018954165
  azimuth_deg: 25.3700061553
  elevation_deg: 17.5493451298
  width_deg: 9.32892982738
  height_deg: 32.3130174603
  in_view: false
seed: 7
sensor_seed: 143
