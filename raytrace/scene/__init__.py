"""The scene: ``model`` (frozen dataclasses), ``validate`` (the key-path reader), ``load`` (YAML →
model). Imports no stage: the camera framing's measurement of the meshes is passed in
(raytrace/framing.py)."""
