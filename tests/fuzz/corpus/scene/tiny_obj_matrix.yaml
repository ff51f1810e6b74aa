camera:
  width: 16
  height: 12
  fx: 20.0
  fy: 20.0
  cx: 7.5
  cy: 5.5
  camera_from_world: [1, 0, 0, 0, 0, -1, 0, 0, 0, 0, -1, 2, 0, 0, 0, 1]
surfaces:
  - mesh: tri.obj
    name: tri
    transform: [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0.1], [0, 0, 0, 1]]
    albedo: 0.5
  - plane: {center: [0, 0, 0], normal: [0, 0, 1], size: 4.0}
input: {encoding: linear, mono: true}
