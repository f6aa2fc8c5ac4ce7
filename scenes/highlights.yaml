# Highlights: the same sphere with Phong (left) and Blinn-Phong (right) highlights of equal
# exponent — Blinn-Phong's highlight is wider for the same p — over a Lambert ground with shadows.
camera: {position: [0.0, 1.2, 5.0], look_at: [0.0, 0.2, 0.0], fov: 40}
image: {width: 320, height: 240}
ambient: [0.05, 0.05, 0.05]
lights:
  - {type: directional, direction: [-0.4, -1.0, -0.8], shadows: true}
materials:
  phong: {diffuse: [0.2, 0.35, 0.75], specular: 0.6, exponent: 48, highlight: phong}
  blinn: {diffuse: [0.2, 0.35, 0.75], specular: 0.6, exponent: 48, highlight: blinn-phong}
  ground: {diffuse: 0.6}
objects:
  - {shape: sphere, center: [-1.1, 0.2, 0], radius: 0.9, subdivisions: 6, material: phong}
  - {shape: sphere, center: [1.1, 0.2, 0], radius: 0.9, subdivisions: 6, material: blinn}
  - {shape: plane, center: [0, -0.7, 0], size: 20, material: ground}
