frame: 47
time_s: 1.88
kind: walking_occluder
global_scale: 1
occluder:
  kind: capsule
  position_m: [2.5, -0.967741935484, 0]
  height_m: 1.75
  radius_m: 0.225
  distance_m: 2.81995557655
  azimuth_deg: 338.838740183
  elevation_deg: 18.0766222705
  width_deg: 9.62912684374
  height_deg: 33.1364086832
  in_view: false
seed: 7
sensor_seed: 54
