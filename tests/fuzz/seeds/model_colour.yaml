camera: {width: 8, height: 8, fx: 10.0, fy: 10.0, cx: 3.5, cy: 3.5,
         distortion: [0.1, -0.05, 0.001, -0.002, 0.007],
         rvec: [2.4, 0, 0], tvec: [0, 0, 1.0]}
model: {width: 4, height: 4, env: {height: 2, width: 4}, samples_per_pixel: 1, samples_per_texel: 2, bounces: 1, indirect_samples: 1}
surfaces:
  - mesh: tri.obj
    albedo: [0.2, 0.5, 0.7]
  - plane: {center: [0, 0, 0], normal: [0, 0, 1], size: 4.0}
    albedo: 0.8
input: {encoding: gamma, gamma: 2.4, mono: false}
