# true.yaml with a bounce pass (docs/ALBEDO.md): the same bunny at 0.6 on the
# patched, striped ground, bounces 2 and 16 continuation paths per sub-pixel
# point, the settings `umbra albedo --rebuilds` builds with. The env maps the
# estimated albedo gives are compared with this model's (--truth-env-model):
# a true-albedo model that has the frames' bounce light.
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
  bounces: 2
  indirect_samples: 16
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
