# Two-sided lighting: two planes seen from the front and lit from behind. The left one is
# one-sided (ambient only); the right one is two-sided, lit by the mirrored light as |n·l|,
# with the mirrored light's own highlight.
camera: {position: [0.0, 0.0, 4.0], look_at: [0.0, 0.0, 0.0], fov: 40}
image: {width: 320, height: 160}
ambient: [0.08, 0.08, 0.08]
lights:
  - {type: directional, direction: [0.3, -0.2, 1.0], color: [1.0, 0.9, 0.8]}
materials:
  one_sided: {diffuse: [0.2, 0.7, 0.3], specular: 0.4, exponent: 16}
  two_sided: {diffuse: [0.2, 0.7, 0.3], specular: 0.4, exponent: 16, two_sided: true}
objects:
  - {shape: plane, center: [-0.8, 0, 0], normal: [0, 0, 1], size: 1.4, material: one_sided}
  - {shape: plane, center: [0.8, 0, 0], normal: [0, 0, 1], size: 1.4, material: two_sided}
