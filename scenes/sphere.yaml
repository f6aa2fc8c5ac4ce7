# A closed-form scene: an icosphere (20,480 triangles, exact normals) on a plane under one
# directional light, with a Blinn-Phong highlight and a shadow. Spheres and planes have exact
# ray intersections, so the regression suite checks this scene's reference against
# raytrace.analytic (the exact image).
camera: {position: [0.0, 1.6, 4.2], look_at: [0.0, 0.7, 0.0], fov: 35}
image: {width: 320, height: 240, samples: 4, background: [0.05, 0.06, 0.08]}
ambient: [0.05, 0.05, 0.05]
lights:
  - {type: directional, direction: [-0.5, -1.0, -0.4], color: [1.0, 0.97, 0.92], shadows: true}
materials:
  glaze: {diffuse: [0.7, 0.3, 0.25], specular: 0.6, exponent: 64, highlight: blinn-phong}
  floor: {diffuse: [0.6, 0.6, 0.6]}
objects:
  - {shape: sphere, center: [0.0, 0.8, 0.0], radius: 0.8, subdivisions: 5, material: glaze}
  - {shape: plane, center: [0, 0, 0], normal: [0, 1, 0], size: 20, material: floor}
