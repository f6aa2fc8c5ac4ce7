# A glazed Utah teapot (Martin Newell's, public domain; see meshes/CREDITS.md) on a floor, for
# `raytrace turntable`: the key light stays fixed in the world while the camera circles, so
# the sharp Blinn-Phong highlights slide over the body, lid and spout from frame to frame.
camera: {position: [0.0, 1.5, 3.4], look_at: [0.0, 0.42, 0.0], fov: 30}
image: {width: 400, height: 300, samples: 4, background: [0.03, 0.03, 0.04]}
ambient: [0.05, 0.05, 0.06]
lights:
  - {type: directional, direction: [-0.5, -1.0, -0.7], color: [1.0, 0.97, 0.92], shadows: true}
  - {type: directional, direction: [0.9, -0.3, 0.2], color: [0.18, 0.22, 0.3], shadows: false}
materials:
  glaze: {diffuse: [0.5, 0.1, 0.07], specular: 0.7, exponent: 150, highlight: blinn-phong}
  floor: {diffuse: [0.55, 0.55, 0.55]}
objects:
  - mesh: meshes/teapot.obj
    material: glaze
    normals: smooth
    transform: {scale: 0.3, translate: [-0.065, 0.0, 0.0]}
  - {shape: plane, center: [0, 0, 0], normal: [0, 1, 0], size: 40, material: floor}
turntable: {frames: 36, degrees: 360, start_angle: 0, light_follows: false, fps: 12}
