camera: {width: 8, height: 8, fx: 10.0, fy: 10.0, cx: 3.5, cy: 3.5,
         distortion: [0.1, -0.05, 0.001, -0.002, 0.007],
         rvec: [3.14159, 0, 0], tvec: [0, 0, 1.0]}
model: {width: 4, height: 4, env: {height: 2, width: 4}, samples_per_pixel: 1, samples_per_texel: 1, mask: mask.png}
surfaces:
  - mesh: tri.ply
    rotation: {axis: [0, 0, 1], degrees: 30}
    scale: [1, 2, 1]
    albedo: {texture: tex.png, encoding: linear}
  - plane: {center: [0, 0, 0], normal: [0, 0, 1], size: [2.0, 3.0]}
    albedo: [0.1, 0.2, 0.3]
    observed: false
regularization: {lambda_s: 0.5, lambda_r: 1.0e-3}
input: {encoding: gamma, gamma: 2.4, saturation: 0.95, mono: false}
