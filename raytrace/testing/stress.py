"""The numerical-stability cases (issue 4): every case, its measured figure, and whether it passes.

Each case builds its scene in code (``raytrace.scene_from_dict``), renders it, and measures
one figure against what "right" means for it: a count that must be 0, an error bound, an
identity. ``run_cases`` runs them all as the table tools/stress.py prints (and reports, at large
sizes); tests/test_stability.py asserts the same figures at small sizes through the same
functions, so the table and the tests cannot drift apart.

Importing this module adds a handler to the ``raytrace`` logger that counts the renderer's
NaN/Inf guard (:func:`nonfinite_warnings`).
"""

from __future__ import annotations

import logging
import math
import os
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..accel import Accelerator, Hits
from ..camera import CameraFrame
from ..framing import scene_from_dict
from ..geometry import build_meshes
from ..pipeline.options import RenderOptions
from ..pipeline.render import render
from ..surface import PackedGeometry, surface_interaction
from .scenes import KEY_DIRECTION, sphere_on_plane
from .suite import SCENES

LIGHT = KEY_DIRECTION             # direction light travels in the sphere scenes
AMBIENT = 0.1
GREY = 0.8                        # config.DEFAULT_DIFFUSE


# --------------------------------------------------------------------------------------------
# Scenes
# --------------------------------------------------------------------------------------------

def sphere_scene(scale=1.0, shift=0.0, subdivisions=5, shadows=True, plane=True, width=160,
                 height=120, normals="auto", light=LIGHT, extra_objects=(), materials=None,
                 sphere_material="", samples=1):
    """A sphere of radius ``scale`` resting on a plane y = 0, the whole scene scaled by
    ``scale`` and translated by ``shift`` along (1, 1, 1); one directional light."""
    return sphere_on_plane(
        width, height, samples=samples, ambient=AMBIENT, scale=scale, shift=shift, plane=plane,
        sphere={"subdivisions": subdivisions, "normals": normals, "material": sphere_material},
        lights=[{"type": "directional", "direction": list(light), "shadows": shadows}],
        materials=materials, extra_objects=extra_objects)


class _NonFinite(logging.Handler):
    """Counts the renderer's last-guard warnings: render() replaces NaN/Inf by 0 and logs it,
    so a finite output alone would prove nothing."""

    count = 0

    def emit(self, record):
        if "non-finite" in record.getMessage():
            _NonFinite.count += 1


logging.getLogger("raytrace").addHandler(_NonFinite(logging.WARNING))


def nonfinite_warnings() -> int:
    """How many renders so far produced NaN or Inf before the renderer's last guard."""
    return _NonFinite.count


def with_shadows(d: dict, on: bool) -> dict:
    d = dict(d)
    d["lights"] = [dict(light, shadows=on) for light in d["lights"]]
    return d


def img(d: dict, **options) -> np.ndarray:
    out = render(scene_from_dict(d), options=RenderOptions(**options))
    assert np.isfinite(out).all()
    return out


def write_mesh(vertices, faces, name: str) -> str:
    """A PLY (through trimesh, process=False keeps every vertex and face as given) in a private
    temporary directory; returns its path. PLY stores float32, so callers compare against
    ``np.float32(vertices)``."""
    import trimesh

    path = Path(_tmpdir()) / f"{name}.ply"
    trimesh.Trimesh(np.asarray(vertices, float), np.asarray(faces), process=False).export(str(path))
    return str(path)


_TMP: list = []


def _tmpdir() -> str:
    if not _TMP:
        _TMP.append(tempfile.TemporaryDirectory(prefix="raytrace-stress-"))
    return _TMP[0].name


def icosphere(subdivisions):
    import trimesh

    m = trimesh.creation.icosphere(subdivisions=subdivisions)
    return np.asarray(m.vertices), np.asarray(m.faces)


def mesh_scene(path, normals="smooth", light=LIGHT, shadows=True,
               camera=((0.0, 1.5, 4.0), (0.0, 0.0, 0.0)),
               width=96, height=72, ambient=AMBIENT, material=None, lights=None, **obj):
    d = {"camera": {"position": list(camera[0]), "look_at": list(camera[1]), "fov": 45},
         "image": {"width": width, "height": height}, "ambient": ambient,
         "lights": lights if lights is not None else [{"type": "directional",
                                                       "direction": list(light),
                                                       "shadows": shadows}],
         "materials": {"m": material} if material else {},
         "objects": [dict({"mesh": path, "normals": normals, "material": "m" if material else ""},
                          **obj)]}
    return d


def shadow_difference(d: dict, **options) -> tuple[int, int, float]:
    """(pixels that differ with and without shadows, pixels covered, largest difference)."""
    a, b = img(with_shadows(d, True), **options), img(with_shadows(d, False), **options)
    differ = np.any(a != b, axis=2)
    covered = np.any(b != 0, axis=2)
    return int(differ.sum()), int(covered.sum()), float(np.abs(a - b).max())


# --------------------------------------------------------------------------------------------
# Measurements
# --------------------------------------------------------------------------------------------

def acne_convex(scale, shift, width=160, height=120, normals="auto"):
    """A lone sphere (convex; smooth normals by default, or ``normals="flat"``): pixels that
    change when shadows are turned on. Right: 0."""
    return shadow_difference(sphere_scene(scale, shift, plane=False, width=width, height=height,
                                          normals=normals))


def plane_pixels(d: dict):
    """Per pixel of ``d`` (a sphere_scene): the classes its centre ray falls in, computed in
    float64 against the *analytic* sphere (the icosphere's vertices lie on it, so the mesh is
    inside it) and the plane. Returns (must_be_lit, must_be_shadowed) boolean (H, W) masks of
    plane pixels: lit = the ray toward the light passes the true sphere by more than 1% of its
    radius; shadowed = it passes within 0.9 of the radius (inside the icosphere's inscribed
    sphere for subdivisions >= 2)."""
    scene = scene_from_dict(d)
    w, h = scene.image.width, scene.image.height
    frame = CameraFrame.from_camera(scene.camera, w, h)
    pix = np.arange(w * h)
    dirs = frame.directions(pix, np.full((len(pix), 2), 0.5))
    sphere, plane = scene.objects[0], scene.objects[1]
    c, r = np.asarray(sphere.center), sphere.radius
    o = frame.origin
    y0 = plane.center[1]
    t_plane = (y0 - o[1]) / dirs[:, 1]
    p = o + t_plane[:, None] * dirs
    half = 0.5 * plane.size[0]
    on_plane = (t_plane > 0) & (np.abs(p[:, 0] - plane.center[0]) < 0.98 * half) & \
               (np.abs(p[:, 2] - plane.center[2]) < 0.98 * half)
    # the eye ray must miss the true sphere by a margin (the mesh lies inside it)
    oc = o - c
    b = dirs @ oc
    miss = (b * b - (oc @ oc - (1.02 * r) ** 2)) < 0
    l = -np.asarray(d["lights"][0]["direction"], float)  # noqa: E741 (light vector)
    l /= np.linalg.norm(l)  # noqa: E741 (light vector)
    pc = c - p
    along = pc @ l
    dist = np.linalg.norm(pc - along[:, None] * l, axis=1)
    toward = along > 0
    lit = on_plane & miss & ~(toward & (dist < 1.01 * r))
    shadowed = on_plane & miss & toward & (dist < 0.9 * r)
    return lit.reshape(h, w), shadowed.reshape(h, w)


def acne_plane(scale, shift, width=160, height=120, subdivisions=5):
    """Sphere on a plane: plane pixels outside the analytic shadow that are not lit, and pixels
    inside it that are lit. Right: (0, 0). Returns (wrongly dark, lit checked, wrongly lit,
    shadowed checked)."""
    d = sphere_scene(scale, shift, subdivisions=subdivisions, width=width, height=height)
    lit, shadowed = plane_pixels(d)
    a, b = img(with_shadows(d, True)), img(with_shadows(d, False))
    ambient_only = GREY * AMBIENT
    wrong_dark = lit & np.any(a != b, axis=2)
    wrong_lit = shadowed & np.any(np.abs(a - ambient_only) > 1e-6, axis=2)
    return int(wrong_dark.sum()), int(lit.sum()), int(wrong_lit.sum()), int(shadowed.sum())


def terminator(subdivisions, fix, width=160, height=120, scale=1.0, shift=0.0):
    """Icosphere with smooth normals alone: pixels that change when shadows are turned on."""
    d = sphere_scene(scale, shift, subdivisions=subdivisions, plane=False, normals="smooth",
                     width=width, height=height)
    return shadow_difference(d, terminator_fix=fix)


def hit_position_error(shift, recentre=True, n=64):
    """How far the two ways to get a hit point land from the truth, on a tilted square 10 wide
    centred ``shift`` along (1, 1, 1), seen from 5 away; the truth is the float64 intersection
    of the float64 ray with the float64 plane. Returns, as maxima over n*n rays in world units,
    ``{"bary": (distance off the plane, distance from the truth), "otd": (same for o + t·d)}``.
    The distance off the plane is what shadow-ray offsets must cover. ``recentre=False`` traces
    in the world frame (Embree's frame origin at (0, 0, 0)) to show what recentring buys."""
    centre = np.full(3, float(shift))
    d = {"camera": {"position": (centre + [1.0, 4.0, 3.0]).tolist(), "look_at": centre.tolist(),
                    "fov": 60},
         "image": {"width": n, "height": n},
         "objects": [{"shape": "plane", "center": centre.tolist(), "normal": [0.3, 1.0, 0.2],
                      "size": 10}]}
    scene = scene_from_dict(d)
    meshes = build_meshes(scene)
    origin = None if recentre else np.zeros(3)
    accel = Accelerator(meshes, origin)
    geo = PackedGeometry.from_meshes(meshes, {"": 0}, origin)
    frame = CameraFrame.from_camera(scene.camera, n, n)
    pix = np.arange(n * n)
    dirs = frame.directions(pix, np.full((len(pix), 2), 0.5))
    c = accel.origin                       # everything below is in Embree's frame
    o = np.broadcast_to(frame.origin - c, dirs.shape)
    hits = accel.intersect(o, dirs)
    ok = hits.geom >= 0
    h = Hits(*(a[ok] for a in (hits.geom, hits.prim, hits.u, hits.v, hits.t)))
    p_bary = surface_interaction(geo, h, dirs[ok]).p.astype(np.float64)
    p_otd = o[ok] + h.t.astype(np.float64)[:, None] * dirs[ok]
    nrm = np.array([0.3, 1.0, 0.2]) / np.linalg.norm([0.3, 1.0, 0.2])
    t_true = ((centre - frame.origin) @ nrm) / (dirs[ok] @ nrm)
    p_true = (frame.origin - c) + t_true[:, None] * dirs[ok]
    centre = centre - c

    def errors(p):
        return float(np.abs((p - centre) @ nrm).max()), float(np.linalg.norm(p - p_true,
                                                                             axis=1).max())

    return {"bary": errors(p_bary), "otd": errors(p_otd)}


def tilted_plane(scale, shift, grazing_degrees=80.0, width=160, height=120):
    """A square of side 20·scale on a plane whose normal is no axis (its vertices are not round
    float32 numbers), lit ``grazing_degrees`` away from its normal, nothing above it: every pixel
    must be lit, so shadows on and off must give the same image."""
    n = np.array([0.3, 1.0, 0.2]) / np.linalg.norm([0.3, 1.0, 0.2])
    a = np.cross(n, [1.0, 0.0, 0.0])
    a /= np.linalg.norm(a)
    centre = np.full(3, float(shift)) + scale * np.array([0.123, 0.456, 0.789])
    g = math.radians(grazing_degrees)
    to_light = math.cos(g) * n + math.sin(g) * a
    return {"camera": {"position": (centre + scale * (3 * n + 2 * a)).tolist(),
                       "look_at": centre.tolist(), "fov": 50},
            "image": {"width": width, "height": height}, "ambient": AMBIENT,
            "lights": [{"type": "directional", "direction": (-to_light).tolist()}],
            "objects": [{"shape": "plane", "center": centre.tolist(), "normal": n.tolist(),
                         "size": 20 * scale}]}


def offset_sweep(exponents=(16, 18, 20, 22, 24, 26), width=160, height=120):
    """Acne (pixels that change with shadows) on tilted planes at scales 1e-4, 1, 1e4 and shifted
    1e5, for SHADOW_OFFSET_RELATIVE = 2**-k. Returns {k: total acne pixels}."""
    from .. import config

    saved = config.SHADOW_OFFSET_RELATIVE
    out = {}
    try:
        for k in exponents:
            config.SHADOW_OFFSET_RELATIVE = 2.0 ** -k
            out[k] = sum(shadow_difference(tilted_plane(s, sh, 80.0, width, height))[0]
                         for s, sh in ((1e-4, 0), (1, 0), (1e4, 0), (1, 1e5)))
    finally:
        config.SHADOW_OFFSET_RELATIVE = saved
    return out


def translation_invariance(shift=1e5, width=160, height=120):
    """The sphere-on-a-plane scene lit by a point and a spot light, with shadows and highlights,
    against the same scene with camera, lights and objects all moved by ``shift`` along
    (1, 1, 1). Returns (largest pixel difference, pixels differing by more than 1e-4)."""
    def scene(t):
        d = sphere_scene(1.0, t, width=width, height=height,
                         materials={"s": {"specular": 0.5, "exponent": 40}}, sphere_material="s")
        d["lights"] = [{"type": "point", "position": [t - 1.5, t + 3.0, t + 1.0],
                        "intensity": 12.0},
                       {"type": "spot", "position": [t + 2.0, t + 3.0, t + 2.0],
                        "direction": [-1.0, -1.5, -1.0],
                        "intensity": 10.0, "outer_angle": 25.0, "inner_angle": 15.0}]
        return d
    a, b = img(scene(0.0)), img(scene(shift))
    diff = np.abs(a - b)
    return float(diff.max()), int(np.any(diff > 1e-4, axis=2).sum())


def light_in_plane(width=96, height=72):
    """n·l = 0: a plane lit exactly edge-on, with Phong and Blinn-Phong highlights. Every plane
    pixel must be c_r·c_a exactly. Returns the largest deviation over plane pixels."""
    worst = 0.0
    for highlight in ("phong", "blinn-phong"):
        d = {"camera": {"position": [0.3, 2.0, 3.0], "look_at": [0, 0, 0]},
             "image": {"width": width, "height": height, "background": 0.5}, "ambient": AMBIENT,
             "lights": [{"type": "directional", "direction": [1.0, 0.0, 0.0]},
                        {"type": "directional", "direction": [0.0, 0.0, -1.0], "shadows": False}],
             "materials": {"m": {"specular": 1.0, "exponent": 8, "highlight": highlight}},
             "objects": [{"shape": "plane", "size": 50, "material": "m"}]}
        a = img(d)
        plane = np.any(a != 0.5, axis=2)
        assert plane.sum() > 0.5 * width * height
        worst = max(worst, float(np.abs(a[plane] - np.float32(GREY) * np.float32(AMBIENT)).max()))
    return worst


def eye_opposite_light():
    """e + l = 0 (h undefined) in the shading functions, and the nearest a render gets to it:
    a two-sided plane seen straight down (3x3 image: the centre ray is exactly -y) lit from
    straight below. Returns (Blinn-Phong at e = -l, which must be 0; Phong at e = -l against its
    closed form max(0, 1 - 2 (e·n)^2)^p; the centre pixel against its closed form
    c_r (c_a + 1) + c_p). Floating-point errors raise inside the shading functions."""
    from ..shading import blinn_phong, phong

    n = np.array([[0.0, 1.0, 0.0]] * 3)
    e = np.array([[0.0, 1.0, 0.0], [0.6, 0.8, 0.0], [0.0, 0.0, 1.0]])
    with np.errstate(all="raise"):
        bp = blinn_phong(n, e, -e, 32.0)
        ph = phong(n, e, -e, 32.0)
    d = {"camera": {"position": [0, 3, 0], "look_at": [0, 0, 0], "up": [0, 0, -1]},
         "image": {"width": 3, "height": 3}, "ambient": AMBIENT,
         "lights": [{"type": "directional", "direction": [0, 1, 0]}],
         "materials": {"m": {"specular": 0.5, "exponent": 16, "two_sided": True}},
         "objects": [{"shape": "plane", "size": 4, "material": "m"}]}
    a = img(d)
    closed = GREY * (AMBIENT + 1.0) + 0.5
    ph_closed = np.maximum(0.0, 1.0 - 2.0 * (e @ n[0]) ** 2) ** 32.0
    return (float(np.abs(bp).max()), float(np.abs(ph - ph_closed).max()),
            float(np.abs(a[1, 1] - closed).max()))


def rays_parallel_to_plane(width=97, height=73):
    """The camera in a plane's own plane (odd height: the middle row's rays run exactly along
    it), a sphere behind. An edge-on plane has no area to show. Returns (pixels that differ by
    more than 1e-5 from the same view without the plane, which must be 0; the largest value, which
    must not exceed
    c_r (c_a + 1)). No shadows: the plane would rightly shade the sphere's lower half."""
    base = {"camera": {"position": [0, 0, 6], "look_at": [0, 0, 0]},
            "image": {"width": width, "height": height}, "ambient": AMBIENT,
            "lights": [{"type": "directional", "direction": [0.2, -1, -0.4], "shadows": False}],
            "objects": [{"shape": "sphere", "center": [0, 0, -3], "radius": 1.5,
                         "subdivisions": 3}]}
    with_plane = dict(base, objects=base["objects"] + [{"shape": "plane", "size": 8}])
    a, b = img(with_plane), img(base)
    # 1e-5: the plane moves Embree's frame (accel.frame_origin), so the sphere's float32
    # coordinates, and its shading, change by an ulp or so
    return int(np.any(np.abs(a - b) > 1e-5, axis=2).sum()), float(a.max())


def degenerate_triangles(subdivisions=3, width=96, height=72):
    """Zero-area triangles (repeated indices, collinear corners, all corners equal) appended to
    an icosphere must change nothing: returns the largest pixel difference from the clean mesh."""
    v, f = icosphere(subdivisions)
    v = np.float32(v).astype(float)
    a = int(f[0, 0])
    anti = int(np.argmin(np.abs(v + v[a]).sum(axis=1)))   # the antipode (icospheres are symmetric)
    assert np.array_equal(v[anti], -v[a])
    v2 = np.vstack([v, np.zeros(3)])                      # the centre: exactly collinear with both
    m = len(v)
    bad = np.array([[0, 0, 1], [2, 3, 3], [4, 4, 4], [a, m, anti], [f[5, 1], f[5, 1], f[5, 2]]])
    clean = write_mesh(v, f, "clean")
    dirty = write_mesh(v2, np.vstack([f[:7], bad, f[7:]]), "dirty")
    return float(np.abs(img(mesh_scene(dirty)) - img(mesh_scene(clean))).max())


def needle_plane(strips=20000, aspect=None, width=96, height=72):
    """A unit square cut into ``strips`` needle triangles (aspect ratio ``2·strips``), exactly
    planar in the file (y = 0) and tilted by its transform so its vertices are no round float32
    numbers; smooth normals, shadows on. Returns (pixels that change with shadows; the largest
    deviation of a square pixel from the closed form c_r (c_a + n·l) with n·l = 0.8; pixels
    of the square)."""
    x = np.linspace(-0.5, 0.5, strips + 1)
    k = strips + 1
    v = np.vstack([np.stack([x, np.zeros(k), np.full(k, -0.5)], 1),
                   np.stack([x, np.zeros(k), np.full(k, 0.5)], 1)])
    i = np.arange(strips)
    # normals +y
    f = np.vstack([np.stack([i, k + i + 1, i + 1], 1), np.stack([i, k + i, k + i + 1], 1)])
    path = write_mesh(v, f, f"needles{strips}")
    rotate = (20.0, 30.0, 10.0)
    from ..geometry import transform_matrix
    from ..scene.model import Transform

    rot = transform_matrix(Transform(rotate=rotate))[:3, :3]
    n, a, b = rot @ [0.0, 1.0, 0.0], rot @ [1.0, 0.0, 0.0], rot @ [0.0, 0.0, 1.0]
    light = -(0.8 * n + 0.6 * a)
    d = mesh_scene(path, light=tuple(light), camera=(tuple(2.0 * n + 0.3 * b), (0.0, 0.0, 0.0)),
                   width=width, height=height, transform={"rotate": list(rotate)})
    d["image"]["background"] = 0.5
    changed, _, _ = shadow_difference(d)
    out = img(d)
    plane = np.any(out != 0.5, axis=2)
    closed = GREY * (AMBIENT + 0.8)
    return changed, float(np.abs(out[plane] - closed).max()), int(plane.sum())


def duplicated_vertices(subdivisions=2, width=96, height=72):
    """An icosphere with every face's corners as separate vertices (an unwelded STL) must shade
    like the welded one: returns the largest pixel difference."""
    v, f = icosphere(subdivisions)
    welded = write_mesh(v, f, "welded")
    soup = write_mesh(v[f.reshape(-1)], np.arange(3 * len(f)).reshape(-1, 3), "soup")
    return float(np.abs(img(mesh_scene(soup)) - img(mesh_scene(welded))).max())


def back_to_back(width=96, height=72):
    """A square whose two triangles are present in both windings on shared vertices, so each
    vertex's averaged normal is exactly zero. Smooth normals, shadows on. Returns the largest
    deviation of a square pixel from the flat closed form c_r (c_a + n·l)."""
    v = np.array([[-1, 0, -1], [1, 0, -1], [1, 0, 1], [-1, 0, 1]], float)
    f = np.array([[0, 2, 1], [0, 3, 2]])
    path = write_mesh(v, np.vstack([f, f[:, ::-1]]), "back_to_back")
    l = np.array([-0.3, -1.0, -0.5])  # noqa: E741 (light vector)
    d = mesh_scene(path, light=tuple(l), camera=((0.5, 3.0, 2.0), (0, 0, 0)), width=width,
                   height=height)
    d["image"]["background"] = 0.5
    out = img(d)
    sq = np.any(out != 0.5, axis=2)
    closed = GREY * (AMBIENT + 1.0 / np.linalg.norm(l))
    return float(np.abs(out[sq] - closed).max()), int(sq.sum())


def non_manifold(width=96, height=72):
    """Three squares sharing one edge (a non-manifold edge) and two triangles sharing only a
    vertex, smooth normals: returns (largest |corner normal| - 1, pixels above the bound
    c_r (c_a + 1), covered pixels)."""
    from ..geometry import build_meshes as _build

    pages = []
    verts = [[0, -1, 0], [0, 1, 0]]
    for ang in (0.0, 2.1, 4.2):
        verts += [[math.cos(ang), -1, math.sin(ang)], [math.cos(ang), 1, math.sin(ang)]]
        k = len(verts) - 2
        pages += [[0, k, k + 1], [0, k + 1, 1]]
    k = len(verts)
    verts += [[1.5, 0, 0], [2.5, 0.5, 0], [2.5, -0.5, 0], [3.5, 1, 0], [3.5, -1, 0]]
    pages += [[k, k + 2, k + 1], [k + 1, k + 4, k + 3]]      # a bowtie: one shared vertex
    path = write_mesh(np.array(verts, float), np.array(pages), "non_manifold")
    d = mesh_scene(path, camera=((1.0, 1.5, 5.0), (1.0, 0.0, 0.0)), width=width, height=height)
    meshes = _build(scene_from_dict(d))
    unit = float(np.abs(np.linalg.norm(meshes[0].corner_normals, axis=-1) - 1.0).max())
    out = img(d)
    bound = GREY * (AMBIENT + 1.0) * (1 + 1e-6)
    return unit, int((out > bound).sum()), int(np.any(out > 0, axis=2).sum())


def open_bowl(subdivisions=3, width=96, height=72):
    """The lower half of an icosphere (an open mesh) seen from above, lit straight down: the
    inside is concave toward the light and nothing blocks it. Returns the pixels that change
    with shadows, and the pixels covered."""
    v, f = icosphere(subdivisions)
    keep = (v[f][:, :, 1] <= 1e-9).all(axis=1)
    path = write_mesh(v, f[keep], "bowl")
    d = mesh_scene(path, light=(0.0, -1.0, 0.0), camera=((0.0, 4.0, 0.3), (0.0, 0.0, 0.0)),
                   width=width, height=height)
    n, covered, _ = shadow_difference(d)
    return n, covered


def fit_to_unit(path) -> dict:
    """A transform that puts a mesh file's bounding box centred at the origin, 2 units across."""
    from ..geometry import load_mesh_file

    v, _, _ = load_mesh_file(path)
    lo, hi = v.min(axis=0), v.max(axis=0)
    s = 2.0 / float((hi - lo).max())
    return {"scale": s, "translate": (-s * 0.5 * (lo + hi)).tolist()}


def real_open_meshes(names=("suzanne", "bunny"), width=96, height=72):
    """Published meshes that are not closed manifolds (scenes/meshes: suzanne is open with
    non-manifold parts, the bunny has holes in its base), smooth averaged normals, a highlight,
    shadows, seen from the front and from below (through the holes). Returns {name: (largest
    value over the bound c_r (c_a + 1) + c_p, renders that needed the NaN guard, pixels
    covered)}."""
    out = {}
    for name in names:
        path = str(SCENES / "meshes" / f"{name}.obj")
        before = nonfinite_warnings()
        worst, covered = -np.inf, 0
        for camera in (((0.0, 0.4, 3.0), (0.0, 0.0, 0.0)), ((0.3, -3.0, 0.5), (0.0, 0.0, 0.0))):
            d = mesh_scene(path, camera=camera, width=width, height=height,
                           material={"specular": 0.5, "exponent": 30})
            d["objects"][0]["transform"] = fit_to_unit(path)
            a = img(d)
            worst = max(worst, float(a.max()) - (GREY * (AMBIENT + 1.0) + 0.5))
            covered += int(np.any(a > 0, axis=2).sum())
        out[name] = (worst, nonfinite_warnings() - before, covered)
    return out


def camera_inside(width=96, height=72):
    """The camera at the centre of a closed icosphere. A directional light outside: every pixel
    must be c_r·c_a (all in shadow). A point light at the camera: shadows must change nothing.
    Returns (largest deviation from c_r·c_a, pixels that change with shadows for the point
    light)."""
    sphere = {"shape": "sphere", "radius": 2.0, "subdivisions": 3}
    d = {"camera": {"position": [0, 0, 0], "look_at": [0, 0, -1], "fov": 90},
         "image": {"width": width, "height": height}, "ambient": AMBIENT,
         "lights": [{"type": "directional", "direction": [0.2, -1, -0.3]}], "objects": [sphere]}
    outside = img(d)
    dev = float(np.abs(outside - np.float32(GREY) * np.float32(AMBIENT)).max())
    d["lights"] = [{"type": "point", "position": [0.1, 0.2, 0.0], "intensity": 4.0}]
    n, _, _ = shadow_difference(d)
    return dev, n


# p = 0 against p = 1e-3: x**1e-3 > 0.902 for every positive float32 x (>= 1.4e-45), so with
# c_p = c_l = 1 the two differ by less than 0.1 where x > 0; a 0**0 = 1 highlight where x <= 0
# would differ by 1.
CONTINUITY = 0.1


def exponents(width=96, height=72):
    """Highlights with exponents 0, 1e-3 and 1e5 (Phong and Blinn-Phong) on a sphere. Returns
    {(highlight, p): largest value}, and per highlight the largest difference between p = 0 and
    p = 1e-3 (continuity in p; see CONTINUITY)."""
    out, images = {}, {}
    for hl in ("phong", "blinn-phong"):
        for p in (0.0, 1e-3, 1e5):
            d = sphere_scene(1.0, 0.0, subdivisions=4, plane=False, width=width, height=height,
                             materials={"s": {"specular": 1.0, "exponent": p, "highlight": hl}},
                             sphere_material="s")
            images[hl, p] = img(d)
            out[hl, p] = float(images[hl, p].max())
    cont = {hl: float(np.abs(images[hl, 0.0] - images[hl, 1e-3]).max())
            for hl in ("phong", "blinn-phong")}
    return out, cont


def colour_extremes(width=96, height=72):
    """Colours 0 and 1e6. Returns (largest object value with c_r = c_p = 0 (must be 0), the
    largest relative error of the image with c_l = 1e6 against 1e6 x the image with c_l = 1
    (ambient 0, so the image is linear in c_l), and the largest value with c_l = 1e6)."""
    black = sphere_scene(1.0, 0.0, width=width, height=height, plane=False,
                         materials={"k": {"diffuse": 0.0, "specular": 0.0}}, sphere_material="k")
    black["image"]["background"] = 0.5
    a = img(black)
    obj = np.any(a != 0.5, axis=2)
    zero = float(np.abs(a[obj]).max())
    d = sphere_scene(1.0, 0.0, width=width, height=height,
                     materials={"s": {"specular": 0.5, "exponent": 20}}, sphere_material="s")
    d["ambient"] = 0.0
    one = img(d)
    d["lights"] = [dict(d["lights"][0], color=1e6)]
    big = img(d)
    lit = one > 1e-3
    rel = float(np.abs(big[lit] / (1e6 * one[lit]) - 1.0).max())
    return zero, rel, float(big.max())


def image_sizes(large=256, small=64):
    """1x1 against the centre pixel of 3x3 (the same ray: must be equal), and a ``large``-square
    render at 1 sample, box-averaged down to ``small``, against a ``small`` render with
    (large/small)**2 stratified samples (the same pixel footprints, so a misplaced pixel or row
    would show). Returns (1x1 difference, mean absolute difference, its relative mean
    difference, seconds of the large render)."""
    d = sphere_scene(1.0, 0.0, width=1, height=1)
    d["camera"]["look_at"] = [0.0, 1.0, 0.0]      # the centre ray hits the sphere
    one = img(d)
    d["image"] = {"width": 3, "height": 3}
    three = img(d)
    k = large // small
    d["image"] = {"width": small, "height": small, "samples": k * k}
    ref = img(d)
    d["image"] = {"width": large, "height": large}
    t0 = time.perf_counter()
    big = img(d)
    secs = time.perf_counter() - t0
    down = big.reshape(small, k, small, k, 3).mean(axis=(1, 3))
    return (float(np.abs(one[0, 0] - three[1, 1]).max()), float(np.abs(down - ref).mean()),
            float(abs(down.mean() / ref.mean() - 1.0)), secs)


def sample_counts(samples=64, width=64, height=48):
    """1 against ``samples`` per pixel on a flat plane under one light (its colour is the same
    everywhere on it). Returns (the largest difference, over pixels whose 3x3 neighbourhood is all
    plane at 1 sample, between the two images: a box filter of a constant must be the constant;
    the relative difference of the two images' means; how many such pixels were compared)."""
    d = {"camera": {"position": [0.0, 2.0, 4.0], "look_at": [0.0, 0.0, 0.0]},
         "image": {"width": width, "height": height, "background": 0.5}, "ambient": AMBIENT,
         "lights": [{"type": "directional", "direction": [-0.3, -1.0, -0.5]}],
         "objects": [{"shape": "plane", "size": 6}]}
    one = img(d)
    d["image"]["samples"] = samples
    many = img(d)
    plane = np.any(one != 0.5, axis=2)
    pad = np.pad(plane, 1)
    interior = np.ones_like(plane)
    for dy in (0, 1, 2):
        for dx in (0, 1, 2):
            interior &= pad[dy:dy + height, dx:dx + width]
    dev = float(np.abs(many[interior] - one[interior]).max())
    return dev, float(abs(many.mean() / one.mean() - 1.0)), int(interior.sum())


def determinism(width=96, height=72, samples=4):
    """Bit-identical images run to run, with 1 and 2 threads, and with a different tile size.
    Returns the number of differing values in each comparison."""
    d = sphere_scene(1.0, 0.0, width=width, height=height, samples=samples, normals="smooth",
                     subdivisions=2, materials={"s": {"specular": 0.4}}, sphere_material="s")
    a = img(d, threads=2)
    b = img(d, threads=2)
    c = img(d, threads=1)
    e = img(d, threads=2, tile_rays=1000)
    return int((a != b).sum()), int((a != c).sum()), int((a != e).sum())


def big_mesh(count=725, width=320, height=240):
    """A UV sphere of ``2·count·(count-1)`` triangles (2.1M for 725; needles at the poles) read from
    a PLY: convex, so shadows must change nothing. Returns (triangles, pixels changed,
    seconds of one render)."""
    import trimesh

    m = trimesh.creation.uv_sphere(radius=1.0, count=[count, count])
    path = write_mesh(m.vertices, m.faces, f"uv{count}")
    d = mesh_scene(path, normals="smooth", camera=((0.0, 1.5, 4.0), (0.0, 0.0, 0.0)), width=width,
                   height=height)
    t0 = time.perf_counter()
    n, covered, _ = shadow_difference(d)
    return len(m.faces), n, (time.perf_counter() - t0) / 2


# --------------------------------------------------------------------------------------------
# The sweep
# --------------------------------------------------------------------------------------------

@dataclass
class Row:
    """One line of the table. ``passed`` None: a reference figure with no pass/fail (the
    baseline a fix is measured against)."""

    case: str
    figure: str
    passed: bool | None
    seconds: float = 0.0

    @property
    def result(self) -> str:
        return "info" if self.passed is None else ("ok" if self.passed else "FAIL")


def run_cases(quick: bool, only: list[str]):
    size = (160, 120) if quick else (640, 480)
    rows: list[Row] = []

    def case(group):
        def wrap(fn):
            if not only or any(o in group for o in only):
                t0 = time.perf_counter()
                for row in fn():
                    row.seconds = time.perf_counter() - t0
                    rows.append(row)
                    print(f"{row.case:<48} {row.figure:<72} {row.result}", flush=True)
                    t0 = time.perf_counter()
            return fn
        return wrap

    @case("acne")
    def _acne():
        for scale, shift in ((1e-4, 0), (1, 0), (1e4, 0), (1, 1e5)):
            for normals in ("auto", "flat"):
                n, cov, mx = acne_convex(scale, shift, *size, normals=normals)
                yield Row(f"acne convex sphere scale {scale:g} shift "
                          f"{shift:g}{' flat' if normals == 'flat' else ''}",
                          f"{n} of {cov} px change with shadows (max {mx:.3g})", n == 0)
            dark, nl, lit, ns = acne_plane(scale, shift, *size)
            yield Row(f"acne plane scale {scale:g} shift {shift:g}",
                      f"{dark} of {nl} lit px dark; {lit} of {ns} shadow px lit",
                      dark == 0 and lit == 0 and nl > 0 and ns > 0)

    @case("terminator")
    def _terminator():
        for s in (1, 2, 3, 4):
            for fix in (False, True):
                n, cov, mx = terminator(s, fix, *size)
                yield Row(f"terminator icosphere {s} fix {'on' if fix else 'off'}",
                          f"{n} of {cov} px change with shadows (max {mx:.3g})",
                          (n == 0) if fix else None)

    @case("translation")
    def _translation():
        for shift in (1e3, 1e5):
            mx, n = translation_invariance(shift, *size)
            yield Row(f"point+spot scene moved by {shift:g}",
                      f"max |d| vs at origin {mx:.2g}; {n} px differ > 1e-4", n == 0)

    @case("acne offset")
    def _offset():
        for scale, shift in ((1e-4, 0), (1, 0), (1e4, 0), (1, 1e5)):
            n, cov, mx = shadow_difference(tilted_plane(scale, shift, 80.0, *size))
            yield Row(f"acne tilted plane scale {scale:g} shift {shift:g}",
                      f"{n} of {cov} px change with shadows", n == 0)
        sweep = offset_sweep(width=size[0], height=size[1])
        from .. import config
        chosen = -math.log2(config.SHADOW_OFFSET_RELATIVE)
        clean = [k for k, n in sweep.items() if n == 0]
        yield Row("acne vs SHADOW_OFFSET_RELATIVE = 2**-k",
                  ", ".join(f"k={k}: {n}" for k, n in sweep.items()) + f" (k={chosen:g} in use)",
                  chosen in clean and all(k in clean for k in sweep if k <= chosen))

    @case("hitpos")
    def _hitpos():
        for shift in (0.0, 1e3, 1e5):
            for recentre in (True, False):
                e = hit_position_error(shift, recentre, 64 if quick else 256)
                (bo, be), (oo, oe) = e["bary"], e["otd"]
                yield Row(f"hit position shift {shift:g} "
                          f"{'centred frame' if recentre else 'world frame'}",
                          f"off plane: bary {bo:.2g}, o+td {oo:.2g}; error: {be:.2g}, {oe:.2g}",
                          (bo < oo) if recentre else None)

    @case("grazing")
    def _grazing():
        dev = light_in_plane()
        yield Row("n.l = 0 (light in the plane)", f"max |pixel - c_r c_a| = {dev:.2g}", dev <= 1e-7)
        bp, ph, c = eye_opposite_light()
        yield Row("e + l = 0 (eye opposite the light)",
                  f"blinn-phong {bp:g}, phong err {ph:.2g}, centre px err {c:.2g}",
                  bp == 0 and ph <= 1e-12 and c <= 1e-6)
        n, mx = rays_parallel_to_plane()
        yield Row("rays parallel to a plane (edge-on)",
                  f"{n} px differ from no plane; max {mx:.3g}",
                  n == 0 and mx <= GREY * (AMBIENT + 1) + 1e-6)

    @case("degenerate")
    def _degenerate():
        dev = degenerate_triangles()
        yield Row("zero-area triangles appended", f"max px difference from clean mesh {dev:.2g}",
                  dev == 0)
        strips = 2000 if quick else 50000
        n, dev, cov = needle_plane(strips)
        yield Row(f"needle triangles (aspect {2 * strips})",
                  f"{n} px change with shadows; max err {dev:.2g} over {cov} px",
                  n == 0 and dev <= 1e-6 and cov > 0)
        dev = duplicated_vertices()
        yield Row("duplicated vertices (triangle soup)", f"max px difference from welded {dev:.2g}",
                  dev <= 1e-6)
        dev, cov = back_to_back()
        yield Row("back-to-back faces (zero averaged normal)",
                  f"max err vs flat {dev:.2g} over {cov} px", dev <= 1e-6 and cov > 0)
        unit, over, cov = non_manifold()
        yield Row("non-manifold edge and bowtie vertex",
                  f"max ||n_s|-1| {unit:.2g}; {over} values over bound; {cov} px",
                  unit <= 1e-6 and over == 0 and cov > 0)
        n, cov = open_bowl()
        yield Row("open mesh (bowl lit from above)", f"{n} of {cov} px change with shadows",
                  n == 0 and cov > 0)
        for name, (over, guarded, cov) in real_open_meshes().items():
            yield Row(f"open/non-manifold published mesh: {name}",
                      f"max over bound {over:.2g}; {guarded} renders hit the NaN guard; {cov} px",
                      over <= 1e-6 and guarded == 0 and cov > 0)
        dev, n = camera_inside()
        yield Row("camera inside a closed mesh",
                  f"outside light: max err vs c_r c_a {dev:.2g}; inside light: {n} px change",
                  dev <= 1e-7 and n == 0)

    @case("extreme")
    def _extreme():
        maxima, cont = exponents(*size)
        bound = GREY * (AMBIENT + 1) + 1.0 + 1e-6
        for hl in ("phong", "blinn-phong"):
            yield Row(f"exponents 0, 1e-3, 1e5 ({hl})",
                      "max " + ", ".join(f"{maxima[hl, p]:.3g}" for p in (0.0, 1e-3, 1e5))
                      + f"; |p=0 - p=1e-3| {cont[hl]:.2g}",
                      max(maxima[hl, p] for p in (0.0, 1e-3, 1e5)) <= bound and cont[hl]
                      < CONTINUITY)
        zero, rel, big = colour_extremes(*size)
        yield Row("colours 0 and 1e6",
                  f"black max {zero:g}; c_l=1e6 vs 1e6 x c_l=1: rel err {rel:.2g}; max {big:.3g}",
                  zero == 0 and rel <= 1e-6)
        one, mad, rel, secs = image_sizes(256 if quick else 4096, 64 if quick else 512)
        yield Row(f"1x1 and {256 if quick else 4096}^2 images",
                  f"1x1 vs 3x3 centre {one:g}; downsampled vs supersampled: mean |d| {mad:.2g}, "
                  f"means {rel:.2g}; {secs:.1f} s",
                  one == 0 and mad <= 0.01 and rel <= 0.005)
        dev, rel, n = sample_counts(64)
        yield Row("1 and 64 samples",
                  f"constant region: max |d| {dev:.2g} over {n} px; means differ {rel:.2g}",
                  dev <= 1e-6 and n > 0 and rel <= 0.01)
        if not quick:
            tris, n, secs = big_mesh()
            yield Row(f"{tris:,}-triangle mesh (convex, PLY)",
                      f"{n} px change with shadows; {secs:.1f} s per render", n == 0)

    @case("determinism")
    def _determinism():
        runs, threads, tiles = determinism(*size)
        yield Row("identical run to run / 1 vs 2 threads", f"{runs} / {threads} values differ",
                  runs == threads == 0)
        yield Row("same with 1,000-ray tiles", f"{tiles} values differ", None)

    @case("finite")
    def _finite():
        n = nonfinite_warnings()
        yield Row("no NaN/Inf before the last guard (all renders)",
                  f"{n} renders had non-finite values", n == 0)

    return rows


def sweep(quick: bool, only: list[str]) -> tuple[int, list[Row]]:
    """Run the cases (``only``: the groups whose name contains one of these; all when empty),
    printing a line per case: (exit status, 1 when a case failed; the rows)."""
    logging.getLogger("raytrace").setLevel(logging.ERROR)
    logging.getLogger("trimesh").setLevel(logging.ERROR)
    print(f"# raytrace stress sweep, {'quick' if quick else 'full'}; "
          f"load: {os.getloadavg()[0]:.2f}")
    print(f"{'case':<48} {'measured':<72} result")
    t0 = time.perf_counter()
    rows = run_cases(quick, only)
    failed = [r for r in rows if r.passed is False]
    print(f"# {len(rows)} cases, {len(failed)} failed, {time.perf_counter() - t0:.1f} s")
    return (1 if failed else 0), rows


def table(rows: list[Row]) -> str:
    """The rows as a Markdown table (case, measured, result)."""
    def cell(text: str) -> str:
        return text.replace("|", "\\|")
    return "| case | measured | result |\n|---|---|---|\n" + "".join(
        f"| {cell(r.case)} | {cell(r.figure)} | {r.result} |\n" for r in rows)
