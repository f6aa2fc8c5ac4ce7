# Gooch cool-to-warm shading (Gooch et al. 1998), the tone of technical illustration: the
# fandisk CAD part (credit: Hugues Hoppe, see meshes/CREDITS.md) with silhouette lines, beside a
# sphere with the paper's default tones. Surfaces facing the key light are warm, those facing
# away cool; the key light's colour and shadows do not enter the model.
camera: {position: [0.7, 2.0, 4.4], look_at: [0.25, -0.05, -0.4], fov: 38}
image: {width: 480, height: 360, samples: 4, background: [1.0, 1.0, 1.0]}
lights:
  - {type: directional, direction: [0.8, -0.5, -0.5]}
materials:
  part:
    model: gooch
    diffuse: [0.7, 0.7, 0.7]
    cool: [0.0, 0.0, 0.55]
    warm: [0.3, 0.3, 0.0]
    alpha: 0.25
    beta: 0.5
    silhouette: 0.18
    silhouette_color: [0.0, 0.0, 0.0]
  ball: {model: gooch, diffuse: [0.8, 0.2, 0.1], silhouette: 0.15}
objects:
  - mesh: meshes/fandisk.obj
    material: part
    crease_angle: 40
    transform: {scale: 0.4, rotate: [0, 160, 0], translate: [0.1, -6.2, -1.2]}
  - {shape: sphere, center: [1.3, -0.45, -0.2], radius: 0.45, material: ball}
