"""Geometry: meshes and built-in shapes in world space, with their normals.

Every object becomes a ``TriangleMesh`` in world space: float64 vertices, int32 faces, unit face
normals (right-hand rule over the face's vertex order, the way trimesh and Embree's Ng point), and,
for smooth objects, per-corner unit shading normals ``corner_normals[f, k]`` for vertex k of face f.
Per-corner storage serves averaged normals, crease-angle splits and file normals alike.

Averaged vertex normals (Shirley & Marschner, "Surface Shading"): the sum of the adjacent faces'
unit normals, weighted by the face's angle at the vertex (``angle``, Thürmer & Wüthrich 1998: the
result does not depend on how a polygon is triangulated), by face area (``area``) or equally
(``uniform``), made unit.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from . import config
from .errors import SceneError
from .file_materials import material_from_visual
from .scene.model import Object, Scene, Transform
from .textures import srgb_to_linear

log = logging.getLogger("raytrace")


@dataclass(frozen=True)
class TriangleMesh:
    """One object in world space. ``corner_normals`` is None for flat shading."""

    vertices: np.ndarray          # (V, 3) float64
    faces: np.ndarray             # (F, 3) int32
    face_normals: np.ndarray      # (F, 3) float64, unit
    corner_normals: np.ndarray | None  # (F, 3, 3) float32, unit, or None
    material: str                 # name in scene.materials ("" = default)
    key: str                      # the object's key path, for messages
    # Materials from the mesh file (file_materials.py), used when the scene names none:
    # face_material[f] indexes file_materials, -1 = the default material. None: every face
    # has ``material``.
    face_material: np.ndarray | None = None   # (F,) int32
    file_materials: tuple = ()                # tuple[Material, ...]
    # Colours from the mesh file (objects that name no material): linear c_r per corner,
    # corner_colors[f, k] for vertex k of face f (face colours repeat over the three corners);
    # a face whose first value is -1 has none (its material's c_r). None: no face has one.
    corner_colors: np.ndarray | None = None   # (F, 3, 3) float32
    color_source: str = ""                    # "vertex colours", "face colours", both, or ""
    # Texture coordinates per corner (u right, v up, image origin bottom left as in OBJ and
    # trimesh's glTF reader); 0 where the file has none.
    corner_uvs: np.ndarray | None = None      # (F, 3, 2) float32
    # Images embedded in the file (glTF/GLB) that file_materials name as diffuse_texture
    # "<mesh path>#<n>": (H, W, 3) uint8 sRGB-encoded texels, top row first.
    textures: dict = field(default_factory=dict)
    # An exact sphere (``exact: true``): its world-space (cx, cy, cz, r). Its vertices are then
    # the six points c ± r along the axes (its bounding box, and the framing's radius) and its
    # one face a placeholder whose row of the packed geometry holds the sphere
    # (surface.PackedGeometry); only the Embree 4 path's queries trace it (prepare tessellates
    # it for embreex: ``tessellated``).
    sphere: tuple | None = None

    @property
    def smooth(self) -> bool:
        return self.corner_normals is not None


# --------------------------------------------------------------------------------------------
# Loading and building
# --------------------------------------------------------------------------------------------

def build_meshes(scene: Scene) -> list[TriangleMesh]:
    """World-space meshes for every object of the scene, in order (index = Embree geomID).
    Meshes built to frame the camera (build_for_framing) are taken over, not built again."""
    return [_HANDED_ON.pop(_handoff_key(obj, scene.path), None)
            or build_object_cached(obj, scene.path) for obj in scene.objects]


def build_object_cached(obj: Object, scene_file: str = "") -> TriangleMesh:
    """``build_object`` through the set-up cache (mesh_cache.py): the same mesh, bit for bit."""
    from . import mesh_cache

    return mesh_cache.build(obj, scene_file, build_object)


# Meshes the scene loader built to frame a camera, waiting for the render's set-up (one scene's
# worth: a new framing replaces them). Keyed by the object, the scene file and the mesh file's
# size and mtime, so a file edited in between is read again.
_HANDED_ON: dict = {}


def build_for_framing(objects, scene_file: str = "") -> list[TriangleMesh]:
    """Build ``objects`` (for their bounds) and keep them for the next build_meshes."""
    meshes = [build_object_cached(obj, scene_file) for obj in objects]
    _HANDED_ON.clear()
    _HANDED_ON.update({_handoff_key(o, scene_file): m for o, m in zip(objects, meshes,
                                                                      strict=True)})
    return meshes


def _handoff_key(obj: Object, scene_file: str):
    stat = None
    if obj.shape == "mesh":
        try:
            st = Path(obj.mesh).stat()
            stat = (st.st_size, st.st_mtime_ns)
        except OSError:
            return None
    return (obj, scene_file, stat)


def tessellated(obj: Object) -> Object:
    """``obj``, an exact sphere made an icosphere of config.EXACT_SPHERE_FALLBACK_SUBDIVISIONS
    (for the embreex ray path, whose queries have no spheres); any other object unchanged."""
    if not obj.exact:
        return obj
    return replace(obj, exact=False, subdivisions=config.EXACT_SPHERE_FALLBACK_SUBDIVISIONS)


def _exact_sphere(obj: Object) -> TriangleMesh:
    """The TriangleMesh of an exact sphere (TriangleMesh.sphere): the transform's uniform scale
    (the loader rejects others) scales the radius, its matrix moves the centre."""
    matrix = transform_matrix(obj.transform)
    centre = matrix[:3, :3] @ np.asarray(obj.center, np.float64) + matrix[:3, 3]
    radius = float(obj.radius) * abs(float(obj.transform.scale[0]))
    axes = np.concatenate([np.eye(3), -np.eye(3)])
    vertices = centre + radius * axes
    return TriangleMesh(vertices, np.array([[0, 1, 2]], np.int32),
                        _face_normals(vertices, np.array([[0, 1, 2]])), None, obj.material,
                        obj.key, sphere=(*(float(c) for c in centre), radius))


def build_object(obj: Object, scene_file: str = "") -> TriangleMesh:
    if obj.shape == "sphere" and obj.exact:
        return _exact_sphere(obj)
    file_normals = None
    face_material, file_materials = None, ()
    corner_colors, color_source, corner_uvs, textures = None, "", None, {}
    if obj.shape == "mesh":
        parts = _load_parts(obj.mesh, scene_file, f"{obj.key}.mesh")
        vertices, faces, file_normals = _concatenate(parts, obj.mesh, scene_file, f"{obj.key}.mesh")
        if not obj.material:
            face_material, file_materials, textures = _part_materials(parts, obj.mesh, scene_file,
                                                                      f"{obj.key}.mesh")
            corner_colors, color_source = _part_colors(parts, obj.mesh)
        corner_uvs = _part_uvs(parts)
    elif obj.shape == "sphere":
        vertices, faces = _icosphere(obj.subdivisions)
        file_normals = vertices.copy()          # the unit sphere's exact normals
        vertices = vertices * obj.radius + np.asarray(obj.center)
    elif obj.shape == "plane":
        vertices, faces = _plane(np.asarray(obj.center, float), np.asarray(obj.normal, float),
                                 obj.size[0])
    elif obj.shape == "box":
        vertices, faces = _box(np.asarray(obj.center, float), np.asarray(obj.size, float))
    else:  # pragma: no cover - the loader rejects other shapes
        raise SceneError(f"unknown shape {obj.shape!r}", scene_file, f"{obj.key}.shape")

    matrix = transform_matrix(obj.transform)
    vertices = vertices @ matrix[:3, :3].T + matrix[:3, 3]
    if np.linalg.det(matrix[:3, :3]) < 0:
        faces = faces[:, ::-1].copy()           # a mirror keeps outward faces outward
        if file_normals is not None and file_normals.ndim == 3:
            file_normals = file_normals[:, ::-1]
        corner_colors = None if corner_colors is None else corner_colors[:, ::-1].copy()
        corner_uvs = None if corner_uvs is None else corner_uvs[:, ::-1].copy()
    if file_normals is not None:
        normal_matrix = np.linalg.inv(matrix[:3, :3]).T
        file_normals = _unit(file_normals @ normal_matrix.T)

    faces, keep = drop_degenerate(vertices, faces, scene_file, obj.key)
    if file_normals is not None and file_normals.ndim == 3:
        file_normals = file_normals[keep]
    if face_material is not None:
        face_material = face_material[keep]
    if corner_colors is not None:
        corner_colors = corner_colors[keep]
    if corner_uvs is not None:
        corner_uvs = corner_uvs[keep]
    face_normals = _face_normals(vertices, faces)

    mode = obj.normals
    if mode == "auto":
        if obj.shape in ("plane", "box"):
            mode = "flat"
        else:
            mode = "file" if file_normals is not None else "smooth"
    if obj.crease_angle is not None and mode == "auto":
        mode = "smooth"
    if mode == "file" and file_normals is None:
        raise SceneError("normals: file, but the mesh file has no vertex normals", scene_file,
                         f"{obj.key}.normals")

    if mode == "flat":
        corner = None
    elif mode == "file":
        corner = file_normals if file_normals.ndim == 3 else file_normals[faces]
        corner = _fallback_to_face(corner, face_normals)
    else:
        corner = averaged_corner_normals(vertices, faces, face_normals, obj.normal_weighting,
                                         obj.crease_angle)
    return TriangleMesh(vertices, faces.astype(np.int32), face_normals,
                        None if corner is None else corner.astype(np.float32), obj.material,
                        obj.key, face_material, file_materials, corner_colors, color_source,
                        corner_uvs, textures)


def load_mesh_file(path: str, scene_file: str = "", key: str = "mesh"):
    """Read a mesh with trimesh. Returns (vertices (V,3) float64, faces (F,3) int, normals or None).

    ``normals`` are the file's own vertex normals (V, 3) when it has them. Raises SceneError
    naming the scene file and key for a missing, unreadable, empty or non-finite mesh.
    """
    return _concatenate(_load_parts(path, scene_file, key), path, scene_file, key)


def _load_parts(path: str, scene_file: str, key: str) -> list:
    """The non-empty trimesh.Trimesh parts of a mesh file (one per OBJ material group or glTF
    primitive), in world space of the file's scene graph."""
    import trimesh  # here, not at the top: 0.4 s of imports a cached mesh does not need

    p = Path(path)
    if not p.is_file():
        raise SceneError(f"mesh file not found: {path}", scene_file, key)
    try:
        # process=False keeps the file's vertex normals (force='mesh' would drop them).
        loaded = trimesh.load(str(p), process=False, file_type=_file_type(p))
    except Exception as exc:  # trimesh raises many types for bad files
        raise SceneError(f"cannot read mesh {path}: "
                         f"{str(exc).splitlines()[0] if str(exc) else type(exc).__name__}",
                         scene_file, key) from None
    if isinstance(loaded, trimesh.Scene):
        parts = [g for g in loaded.dump() if isinstance(g, trimesh.Trimesh)]
    elif isinstance(loaded, trimesh.Trimesh):
        parts = [loaded]
    else:
        parts = []
    parts = [m for m in parts if len(m.faces) > 0]
    if not parts:
        raise SceneError(f"mesh {path} has no triangles", scene_file, key)
    return parts


def scene_inputs(scene: Scene) -> list[Path]:
    """Every file a render of ``scene`` reads: the scene file and each object's mesh_inputs."""
    found = [Path(scene.path)] if scene.path else []
    for obj in scene.objects:
        if obj.shape == "mesh":
            found += mesh_inputs(obj.mesh)
    return list(dict.fromkeys(p.resolve() for p in found))


def mesh_inputs(path: str | Path) -> list[Path]:
    """The files a mesh file is read from: itself, and for an OBJ its MTL files (``mtllib``)
    and their texture maps (``map_*``), for a glTF its external buffers and images (``uri``).
    Files named but missing are listed too (their absence is part of the input)."""
    path = Path(path)
    found = [path]
    try:
        if path.suffix.lower() == ".obj":
            with open(path, "rb") as f:
                libs = [w for line in f if line.startswith(b"mtllib")
                        for w in line.decode("utf-8", "replace").split()[1:]]
            for lib in libs:
                mtl = path.parent / lib
                found.append(mtl)
                if mtl.is_file():
                    for line in mtl.read_text(encoding="utf-8", errors="replace").splitlines():
                        words = line.split()
                        if len(words) > 1 and words[0].lower().startswith("map_"):
                            found.append(mtl.parent / words[-1])  # the file comes after any options
        elif path.suffix.lower() == ".gltf":
            import json

            doc = json.loads(path.read_text(encoding="utf-8"))
            for item in doc.get("buffers", []) + doc.get("images", []):
                uri = item.get("uri", "") if isinstance(item, dict) else ""
                if uri and not uri.startswith("data:"):
                    from urllib.parse import unquote

                    found.append(path.parent / unquote(uri))
    except (OSError, ValueError, AttributeError, TypeError):
        pass                                   # the mesh loader reports unreadable files
    return list(dict.fromkeys(found))


def _file_type(path: Path) -> str | None:
    """trimesh's file type for ``path``: from its extension, else from its first bytes."""
    from trimesh.exchange.load import mesh_formats

    from .scene.load import sniff_mesh_type

    suffix = path.suffix.lower().lstrip(".")
    return suffix if suffix in mesh_formats() else sniff_mesh_type(path)


def _part_materials(parts, path: str, scene_file: str = "", key: str = ""):
    """(face_material (F,) int32 into materials, materials, embedded textures) of concatenated
    parts, or (None, (), {}) when the file has no materials. Identical materials share one
    entry. A texture the file names but that is missing is a SceneError naming the material."""
    from .file_materials import file_textures

    maps, embedded = file_textures(Path(path), parts, scene_file, key)
    found = [material_from_visual(m.visual, Path(path).name, maps.get(i, ""))
             for i, m in enumerate(parts)]
    if all(f is None for f in found):
        return None, (), {}
    materials = list(dict.fromkeys(f for f in found if f is not None))
    index = [-1 if f is None else materials.index(f) for f in found]
    face_material = np.concatenate([np.full(len(m.faces), i, np.int32)
                                    for m, i in zip(parts, index, strict=True)])
    used = {m.diffuse_texture for m in materials}
    return face_material, tuple(materials), {k: v for k, v in embedded.items() if k in used}


def _part_colors(parts, path: str):
    """(corner_colors (F, 3, 3) float32 or None, source) of concatenated parts: vertex colours
    gathered at each face's corners, face colours repeated; -1 on faces of parts without.
    trimesh holds colours in 8 bits: those of PLY, OBJ and the rest are sRGB-encoded and
    decoded here; glTF's COLOR_0 is linear by the glTF 2.0 specification (float or normalised
    integers alike), so only scaled."""
    kinds = [getattr(m.visual, "kind", None) if getattr(m.visual, "defined", False) else None
             for m in parts]
    if not any(k in ("vertex", "face") for k in kinds):
        return None, ""
    linear = Path(path).suffix.lower() in (".gltf", ".glb")
    out = []
    for m, kind in zip(parts, kinds, strict=True):
        if kind == "vertex":
            rgb = np.asarray(m.visual.vertex_colors)[:, :3][np.asarray(m.faces)]      # (f, 3, 3)
        elif kind == "face":
            rgb = np.repeat(np.asarray(m.visual.face_colors)[:, None, :3], 3, axis=1)
        else:
            out.append(np.full((len(m.faces), 3, 3), -1.0, np.float32))
            continue
        c = rgb.astype(np.float64) / 255.0
        out.append((c if linear else srgb_to_linear(c)).astype(np.float32))
    source = ", ".join(f"{k} colours" for k in ("vertex", "face") if k in kinds)
    return np.concatenate(out), source


def _part_uvs(parts):
    """(F, 3, 2) float32 texture coordinates of concatenated parts (0 for parts without), or
    None when no part has any."""
    uvs = [getattr(m.visual, "uv", None) for m in parts]
    if all(uv is None or len(uv) != len(m.vertices) for uv, m in zip(uvs, parts, strict=True)):
        return None
    out = []
    for uv, m in zip(uvs, parts, strict=True):
        if uv is None or len(uv) != len(m.vertices):
            out.append(np.zeros((len(m.faces), 3, 2), np.float32))
        else:
            out.append(np.asarray(uv, np.float64)[np.asarray(m.faces)].astype(np.float32))
    out = np.concatenate(out)
    return np.where(np.isfinite(out), out, np.float32(0.0))


def _concatenate(parts, path, scene_file, key):
    """(vertices, faces, normals or None) of the parts as one mesh, validated."""
    has_normals = all("vertex_normals" in m._cache.cache for m in parts)
    vertices, faces, normals, offset = [], [], [], 0
    for m in parts:
        v = np.asarray(m.vertices, dtype=np.float64)
        vertices.append(v)
        faces.append(np.asarray(m.faces, dtype=np.int64) + offset)
        if has_normals:
            normals.append(np.asarray(m.vertex_normals, dtype=np.float64))
        offset += len(v)
    vertices = np.concatenate(vertices)
    faces = np.concatenate(faces)
    bad = ~np.isfinite(vertices).all(axis=1)
    if bad.any():
        raise SceneError(f"mesh {path} has {int(bad.sum())} vertices that are NaN or infinite "
                         f"(first: vertex {int(np.argmax(bad))})", scene_file, key)
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise SceneError(f"mesh {path} has faces that index missing vertices", scene_file, key)
    normals = np.concatenate(normals) if has_normals else None
    if normals is not None and not np.isfinite(normals).all():
        normals = None
    return vertices, faces, normals


def transform_matrix(t: Transform) -> np.ndarray:
    """4x4 matrix of ``translate @ Rz @ Ry @ Rx @ scale`` (scale first, rotate X, Y, Z,
    translate)."""
    rx, ry, rz = (math.radians(a) for a in t.rotate)
    m = np.diag([*t.scale, 1.0])
    for axis, angle in ((0, rx), (1, ry), (2, rz)):
        if angle:
            m = _rotation(angle, axis) @ m
    m[:3, 3] += np.asarray(t.translate)
    return m


def _rotation(angle: float, axis: int) -> np.ndarray:
    """4x4 rotation by ``angle`` radians about coordinate axis ``axis`` (right-handed):
    ``cos I + (1 - cos) d dᵀ + sin [d]ₓ`` (Rodrigues), in the operation order of
    trimesh.transformations.rotation_matrix, so that both give the same bits."""
    d = np.eye(3)[axis]
    sina, cosa = np.sin(angle), np.cos(angle)
    m = np.diag([cosa, cosa, cosa, 1.0])
    m[:3, :3] += np.outer(d, d) * (1.0 - cosa)
    d = d * sina
    m[:3, :3] += np.array([[0.0, -d[2], d[1]], [d[2], 0.0, -d[0]], [-d[1], d[0], 0.0]])
    return m


def drop_degenerate(vertices, faces, scene_file="", key=""):
    """Drop zero-area triangles (with a warning). Returns (faces, kept-mask)."""
    faces = np.asarray(faces)
    tri = vertices[faces]
    e0, e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0], tri[:, 2] - tri[:, 1]
    area2 = np.linalg.norm(np.cross(e0, e1), axis=1)
    longest2 = np.maximum.reduce([(e * e).sum(axis=1) for e in (e0, e1, e2)])
    keep = (area2 > config.DEGENERATE_AREA_RELATIVE * longest2) & (longest2 > 0)
    keep &= ((faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2])
             & (faces[:, 0] != faces[:, 2]))
    dropped = int((~keep).sum())
    if dropped == len(faces):
        raise SceneError("every triangle is degenerate (zero area)", scene_file, key)
    if dropped:
        where = ": ".join(p for p in (scene_file, key) if p)
        log.warning("%s: dropped %d degenerate (zero-area) triangle%s", where, dropped,
                    "s" if dropped > 1 else "")
    return faces[keep], keep


# --------------------------------------------------------------------------------------------
# Normals
# --------------------------------------------------------------------------------------------

def averaged_corner_normals(vertices, faces, face_normals, weighting="angle", crease_angle=None):
    """Per-corner shading normals (F, 3, 3) averaged from the faces around each vertex.

    Vertices at the same position count as one (a UV seam or an unwelded file does not break
    the average). With ``crease_angle`` (degrees), a corner averages only the faces around its
    vertex whose normal is within the crease angle of its own face's normal, so sharp edges stay
    sharp and smooth regions stay smooth. Where the weighted sum is zero (two faces back to
    back) the corner takes its face's normal.
    """
    welded = _weld(vertices, faces)
    n_vertices = int(welded.max()) + 1
    weights = _corner_weights(vertices, faces, weighting)         # (F, 3)
    if crease_angle is None:
        contrib = face_normals[:, None, :] * weights[:, :, None]      # (F, 3 corners, 3)
        summed = np.stack([np.bincount(welded.ravel(), contrib[..., c].ravel(), n_vertices)
                           for c in range(3)], axis=1)
        corner = summed[welded]
    else:
        corner = _creased(welded, n_vertices, face_normals, weights, math.radians(crease_angle))
    return _fallback_to_face(corner, face_normals)


def _corner_weights(vertices, faces, weighting):
    if weighting == "uniform":
        return np.ones(faces.shape, dtype=np.float64)
    if weighting == "area":
        tri = vertices[faces]
        area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
        return np.repeat(area[:, None], 3, axis=1)
    import trimesh

    return trimesh.triangles.angles(vertices[faces])   # interior angle at each corner


def _creased(welded, n_vertices, face_normals, weights, crease):
    """Corner normals that average only faces within ``crease`` radians of the corner's face."""
    corner_vertex = welded.ravel()                                  # (3F,)
    corner_face = np.repeat(np.arange(len(welded)), 3)
    order = np.argsort(corner_vertex, kind="stable")
    start = np.searchsorted(corner_vertex[order], np.arange(n_vertices + 1))
    degree = np.diff(start)
    out = np.zeros((len(corner_vertex), 3))
    cos_crease = math.cos(crease)
    # Corners grouped by their vertex's degree: one vectorised pass per distinct degree.
    for d in np.unique(degree[degree > 0]):
        verts = np.nonzero(degree == d)[0]
        fan = order[start[verts][:, None] + np.arange(d)]            # (n, d) corner ids
        fan_faces = corner_face[fan]                                  # (n, d)
        fan_normals = face_normals[fan_faces]                         # (n, d, 3)
        fan_weights = weights.ravel()[fan]                            # (n, d)
        cosines = np.einsum("nik,njk->nij", fan_normals, fan_normals)   # (n, d, d)
        accept = (cosines >= cos_crease - 1e-12) * fan_weights[:, None, :]
        out[fan.ravel()] = np.einsum("nij,njk->nik", accept, fan_normals).reshape(-1, 3)
    return out.reshape(-1, 3, 3)


def _weld(vertices, faces):
    """Face indices into the unique vertex positions (exact float equality).

    A lexicographic sort of the three coordinate columns: 10x faster than
    ``np.unique(axis=0)``, which sorts rows as opaque records.
    """
    order = np.lexsort(vertices.T[::-1])
    ordered = vertices[order]
    new = np.empty(len(vertices), dtype=bool)
    new[0] = True
    np.any(ordered[1:] != ordered[:-1], axis=1, out=new[1:])
    ids = np.empty(len(vertices), dtype=np.int64)
    ids[order] = np.cumsum(new) - 1
    return ids[faces]


def _fallback_to_face(corner, face_normals):
    length = np.linalg.norm(corner, axis=-1, keepdims=True)
    ok = length > 1e-12
    fallback = np.broadcast_to(face_normals[:, None, :], corner.shape)
    return np.where(ok, corner / np.where(ok, length, 1.0), fallback)


def _face_normals(vertices, faces):
    tri = vertices[faces]
    return _unit(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]))


def _unit(v):
    length = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.where(length > 0, length, 1.0)


# --------------------------------------------------------------------------------------------
# Built-in shapes (object space)
# --------------------------------------------------------------------------------------------

def _icosphere(subdivisions):
    """Unit icosphere (trimesh's: vertices on the sphere), 20 * 4**subdivisions triangles."""
    import trimesh

    m = trimesh.creation.icosphere(subdivisions=int(subdivisions), radius=1.0)
    v = np.asarray(m.vertices, dtype=np.float64)
    return v / np.linalg.norm(v, axis=1, keepdims=True), np.asarray(m.faces, dtype=np.int64)


def _plane(center, normal, size):
    """A square of side ``size`` centred at ``center``; its face normals equal ``normal``."""
    n = normal / np.linalg.norm(normal)
    axis = int(np.argmax(np.abs(n)))
    if np.count_nonzero(n) == 1:
        # along an axis: sides run along the other two axes
        a = np.eye(3)[(axis + 1) % 3]
        b = np.cross(n, a)
    else:
        helper = np.eye(3)[int(np.argmin(np.abs(n)))]
        a = np.cross(helper, n)
        a /= np.linalg.norm(a)
        b = np.cross(n, a)
    h = 0.5 * size
    corners = np.array([center + h * (sa * a + sb * b) for sa, sb in ((-1, -1), (1, -1), (1, 1),
                                                                      (-1, 1))])
    faces = np.array([[0, 1, 2], [0, 2, 3]])
    if np.dot(np.cross(corners[1] - corners[0], corners[2] - corners[0]), n) < 0:
        faces = faces[:, ::-1].copy()
    return corners, faces


def _box(center, size):
    import trimesh

    m = trimesh.creation.box(extents=size)
    return np.asarray(m.vertices, dtype=np.float64) + center, np.asarray(m.faces, dtype=np.int64)
