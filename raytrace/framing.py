"""The scene loaders users call: scene/load.py's, with the geometry stage measuring the objects a
camera without a ``position`` is framed on (geometry.build_for_framing keeps the meshes it builds
for the render's set-up, so each file is read once)."""

from __future__ import annotations

from pathlib import Path

from .scene import load
from .scene.model import Scene, Vec3


def measure(objects, scene_file: str = "") -> list:
    """The world-space (n, 3) vertices of each of ``objects`` (scene/load.py's ``Measure``)."""
    # imported here: a scene with a camera, set up from the packed-geometry cache, never needs
    # the geometry module (its TriangleMesh, file materials: about 4 ms of a render's imports)
    from .geometry import build_for_framing

    return [m.vertices for m in build_for_framing(objects, scene_file)]


def load_scene(path: str | Path) -> Scene:
    """Read and validate a YAML scene file, or make the default scene of a mesh file (a file
    trimesh reads: OBJ, PLY, STL, OFF, glTF/GLB, ...). Raises InputError naming the file and key."""
    return load.load_scene(path, measure)


def scene_from_dict(data, file: str = "<scene>", base_dir: str | Path = ".") -> Scene:
    """Validate a parsed YAML document (a dict) into a Scene, framing a camera given no position."""
    return load.scene_from_dict(data, file, base_dir, measure=measure)


def mesh_scene(path: str | Path, view: Vec3 | None = None) -> Scene:
    """The default scene of a mesh file (scene/load.py's mesh_scene), framed on the mesh."""
    return load.mesh_scene(path, view, measure=measure)
