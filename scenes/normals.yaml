# Normal modes: flat, angle-weighted and area-weighted smooth boxes (front row), and the
# fandisk CAD part (credit: Hugues Hoppe, see meshes/CREDITS.md) with a 30-degree crease angle
# that keeps its sharp edges sharp (back).
camera: {position: [0.0, 3.2, 6.5], look_at: [0.0, 0.5, 0.0], fov: 40}
image: {width: 320, height: 240}
ambient: [0.05, 0.05, 0.05]
lights:
  - {type: directional, direction: [-0.5, -1.0, -0.6], shadows: true}
materials:
  clay: {diffuse: [0.75, 0.6, 0.45], specular: 0.25, exponent: 24}
  ground: {diffuse: 0.5}
objects:
  - {shape: box, center: [-1.6, 0.4, 1.0], size: [0.8, 0.8, 1.6], normals: flat, material: clay}
  - {shape: box, center: [0.0, 0.4, 1.0], size: [0.8, 0.8, 1.6], normals: smooth, normal_weighting: angle, material: clay}
  - {shape: box, center: [1.6, 0.4, 1.0], size: [0.8, 0.8, 1.6], normals: smooth, normal_weighting: area, material: clay}
  - mesh: meshes/fandisk.obj
    material: clay
    crease_angle: 30
    transform: {scale: 0.35, rotate: [0, -30, 0], translate: [-0.5, -4.4, -1.0]}
  - {shape: plane, center: [0, 0, 0], size: 20, material: ground}
