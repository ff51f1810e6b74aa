frame: 3
time_s: 3
kind: distant_occluder
global_scale: 1
occluder:
  kind: distant
  azimuth_deg: 180
  elevation_deg: [0, 30]
  elevation_centre_deg: 15
  width_deg: 15
  height_deg: 30
  transmission: 0.05
  hdri_pixels: 946
diff: diff_00003.exr
seed: 7
sensor_seed: 10
