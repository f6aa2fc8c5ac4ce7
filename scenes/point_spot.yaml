# Point and spot lights: a warm point light (inverse-square falloff on the floor) and a cool
# spot light (20-degree inner and 28-degree outer cone) beside a sphere and a box; both cast
# shadows whose rays stop at the light.
camera: {position: [0.0, 2.6, 5.2], look_at: [0.0, 0.4, 0.0], fov: 40}
image: {width: 480, height: 360, samples: 4, background: [0.0, 0.0, 0.0]}
ambient: [0.02, 0.02, 0.02]
lights:
  - {type: point, position: [-1.6, 1.6, 0.8], color: [1.0, 0.8, 0.55], intensity: 3.0}
  - type: spot
    position: [1.6, 3.0, 0.4]
    direction: [-0.3, -1.0, -0.1]
    color: [0.6, 0.8, 1.0]
    intensity: 9.0
    inner_angle: 20
    outer_angle: 28
materials:
  floor: {diffuse: 0.7}
  red: {diffuse: [0.7, 0.15, 0.1], specular: 0.4, exponent: 48}
  white: {diffuse: 0.8, specular: 0.2, exponent: 16}
objects:
  - {shape: plane, center: [0, 0, 0], normal: [0, 1, 0], size: 12, material: floor}
  - {shape: sphere, center: [0.6, 0.6, 0.0], radius: 0.6, material: red}
  - {shape: box, center: [-0.7, 0.35, -0.3], size: 0.7, material: white, transform: {rotate: [0, 30, 0]}}
