# A variant of scenes/demo/scene.yaml for the solver report's sweeps
# (scenes/report/report.yaml): 32x64 env map, 64x64 model image (half the demo's in each direction).
# Everything else is the demo scene's.
camera:
  width: 512
  height: 512
  fx: 1400.0
  fy: 1400.0
  cx: 255.5
  cy: 255.5
  # world-to-camera: the camera sits at (0, -0.919, 0.861) looking at (0, 0, 0.09)
  R: [[1.0, 0.0, 0.0],
      [0.0, -0.64278761, -0.766044443],
      [0.0, 0.766044443, -0.64278761]]
  t: [0.0, 0.068944, 1.257850885]
model:
  width: 64
  height: 64
  env: {height: 32, width: 64}
  samples_per_pixel: 4
  samples_per_texel: 16
  bounces: 0
  seed: 1
surfaces:
  - mesh: ../../assets/bunny.ply
    name: bunny
    albedo: 0.7
  - plane: {center: [0, 0, 0], normal: [0, 0, 1], size: 40.0}
    name: ground
    albedo: 0.8
regularization: {lambda_s: 1.0, lambda_r: 1.0e-2}
# A monochrome camera (grey surfaces need no colour): frames are luminance.
input: {encoding: srgb, saturation: 0.99, mono: true}
