# Auxiliary passes: a sphere with a highlight and a box on a floor, a shadowing key light and a
# spot light, rendered with depth, normal, albedo, per-light shadow, diffuse and specular
# channels beside the colour in one EXR (raytrace render scenes/aovs.yaml -o aovs.exr). For
# every sample, colour = albedo x (ambient + diffuse) + specular.
camera: {position: [0.5, 2.2, 5.0], look_at: [0.0, 0.6, 0.0], fov: 40}
image:
  width: 480
  height: 360
  samples: 4
  background: [0.05, 0.05, 0.07]
  aovs: [depth, normal, albedo, shadow, diffuse, specular]
ambient: [0.08, 0.08, 0.1]
lights:
  - {type: directional, direction: [-0.6, -1.0, -0.4], color: [1.0, 0.95, 0.85]}
  - {type: spot, position: [-2.0, 3.0, 2.0], direction: [0.6, -1.0, -0.6], intensity: 8.0,
     color: [0.5, 0.7, 1.0], inner_angle: 15, outer_angle: 25}
materials:
  glossy: {diffuse: [0.75, 0.25, 0.15], specular: 0.5, exponent: 40}
  matte: {diffuse: [0.3, 0.6, 0.35]}
  floor: {diffuse: 0.65}
objects:
  - {shape: sphere, center: [0.5, 0.7, 0.0], radius: 0.7, material: glossy}
  - {shape: box, center: [-0.9, 0.4, 0.4], size: 0.8, material: matte}
  - {shape: plane, center: [0, 0, 0], normal: [0, 1, 0], size: 12, material: floor}
