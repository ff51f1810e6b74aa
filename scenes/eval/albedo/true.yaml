# The true scene of the albedo evaluation (docs/ALBEDO.md): the bunny at albedo
# 0.6 on a 1.6 m ground whose albedo is a texture of 0.30-0.80 patches with a
# painted 0.90 stripe (make_texture.py). Frames are rendered from it; the
# model built from it is the reference the estimate is scored against.
# The demo's view at a quarter of its resolution: the camera at
# (0, -0.919, 0.861) looking at (0, 0, 0.09).
camera:
  width: 128
  height: 128
  fx: 350.0
  fy: 350.0
  cx: 63.5
  cy: 63.5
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
  - mesh: ../../../assets/bunny.ply
    name: bunny
    albedo: 0.6
  - plane: {center: [0, 0, 0], normal: [0, 0, 1], size: 1.6}
    name: ground
    albedo: {texture: ground_albedo.png, encoding: linear}
regularization: {lambda_s: 1.0, lambda_r: 1.0e-2}
input: {encoding: linear, mono: true}
