# A umbra recording (format: recordings/README.md).
fps: 1
start_time: "2026-06-01T12:20:00Z"
frames:
  pattern: "frame_%05d.png"
  count: 5
encoding: srgb
bit_depth: 16
scene: ../../../scenes/demo/scene.yaml
ground_truth:
  per_frame: "truth/frame_%05d.yaml"
  diff_pattern: "truth/diff_%05d.exr"
generator:
  tool: umbra render --sequence
  command: umbra render scenes/demo/scene.yaml --env assets/hdri/park.exr --sequence recordings/demo/specs/distant.yaml -o recordings/demo/distant.tmp --spp 256 --max-bounces 3 --seed 7 --width 256 --exposure 1.2 --photons-per-unit 20000 --read-noise 0.001 --vignetting 0 --bits 16
  env: assets/hdri/park.exr
  env_size: 256x512
  rotation_deg: 0
  samples_per_pixel: 256
  max_bounces: 3
  rr_start: 2
  base_seed: 7
  exposure: 1.2
  photons_per_unit: 20000
  read_noise: 0.001
  vignetting: 0
  saturation: 1
  bits: 16
  scene_hash: 6384e877dc854862
  truth_env_resolution: 32x64
  spec_file: recordings/demo/specs/distant.yaml
  spec:
    frames: 5
    fps: 1
    start_time: 2026-06-01T12:20:00Z
    kind: distant_occluder
    render_seed: common
    azimuth_start_deg: 60
    azimuth_end_deg: 240
    elevation_deg: [0, 30]
    width_deg: 15
    transmission: 0.05
    present_frames: [1, 4]
