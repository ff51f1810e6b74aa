# A umbra recording (format: recordings/README.md).
fps: 25
start_time: "2026-06-01T12:30:00Z"
frames:
  pattern: "frame_%05d.png"
  count: 75
encoding: srgb
bit_depth: 8
scene: ../../../scenes/demo/scene.yaml
ground_truth:
  per_frame: "truth/frame_%05d.yaml"
generator:
  tool: umbra render --sequence
  command: umbra render scenes/demo/scene.yaml --env assets/hdri/park.exr --sequence recordings/demo/specs/near_sun.yaml -o recordings/demo/near_sun.tmp --spp 64 --max-bounces 3 --seed 7 --width 256 --exposure 1.2 --photons-per-unit 2500 --read-noise 0.004 --vignetting 0 --bits 8
  env: assets/hdri/park.exr
  env_size: 256x512
  rotation_deg: 0
  samples_per_pixel: 64
  max_bounces: 3
  rr_start: 2
  base_seed: 7
  exposure: 1.2
  photons_per_unit: 2500
  read_noise: 0.0040000000000000001
  vignetting: 0
  saturation: 1
  bits: 8
  scene_hash: fcb230cfd72bde49
  truth_env_resolution: 32x64
  spec_file: recordings/demo/specs/near_sun.yaml
  spec:
    frames: 75
    fps: 25
    start_time: 2026-06-01T12:30:00Z
    kind: walking_occluder
    render_seed: common
    path_start: [-2.198, -0.192]
    path_end: [-1.266, -1.808]
    present_frames: [25, 63]
