# The showcase: the Stanford bunny (credit: Stanford University Computer Graphics Laboratory,
# see meshes/CREDITS.md) on a ground plane, a key light with shadows and a fill light.
camera: {position: [0.4, 1.2, 3.4], look_at: [0.0, 0.65, 0.0], fov: 35}
image: {width: 640, height: 480, samples: 1, background: [0.02, 0.02, 0.03]}
ambient: [0.06, 0.06, 0.07]
lights:
  - {type: directional, direction: [-0.6, -1.0, -0.5], color: [1.0, 0.96, 0.9], shadows: true}
  - {type: directional, direction: [0.8, -0.4, 0.3], color: [0.2, 0.25, 0.35], shadows: false}
materials:
  porcelain: {diffuse: [0.8, 0.55, 0.45], specular: 0.5, exponent: 64, highlight: blinn-phong}
  floor: {diffuse: [0.6, 0.6, 0.6]}
objects:
  - mesh: meshes/bunny.obj
    material: porcelain
    transform: {scale: 10, translate: [0.17, -0.33, 0.0]}
  - {shape: plane, center: [0, 0, 0], normal: [0, 1, 0], size: 40, material: floor}
