# Materials from the mesh file: house.obj has five material groups (walls, roof, door, glass,
# chimney) whose Kd, Ks and Ns come from house.mtl; the object names no material, so the
# file's are used. The ground names its own.
camera: {position: [2.4, 1.7, 3.6], look_at: [0.0, 0.7, 0.0], fov: 40}
image: {width: 480, height: 360, samples: 4, background: [0.55, 0.7, 0.9]}
ambient: [0.15, 0.16, 0.2]
lights:
  - {type: directional, direction: [-0.5, -1.0, -0.7], color: [1.0, 0.95, 0.85]}
materials:
  grass: {diffuse: [0.25, 0.45, 0.15]}
objects:
  - {mesh: meshes/house.obj, normals: flat}
  - {shape: plane, center: [0, 0, 0], normal: [0, 1, 0], size: 20, material: grass}
