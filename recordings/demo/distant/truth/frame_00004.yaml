frame: 4
time_s: 4
kind: distant_occluder
global_scale: 1
occluder:
  kind: distant
  azimuth_deg: 240
  elevation_deg: [0, 30]
  elevation_centre_deg: 15
  width_deg: 15
  height_deg: 30
  transmission: 0.05
  hdri_pixels: 903
diff: diff_00004.exr
seed: 7
sensor_seed: 11
