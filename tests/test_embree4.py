"""The Embree 4 C-API ray engine (raytrace/embree4.py) against embreex, and its guarantees:

- rays aimed exactly at the vertices and edges of closed meshes never leak through them;
- it finds the same hits as embreex's path (accel.Accelerator) on the project's scenes;
- its compiled kernels load from Numba's cache in a new process (no recompilation);
- the fallback to embreex happens when asked (RAYTRACE_RAYS=embreex) or when the library is
  missing, and says so.
"""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest
import trimesh

from raytrace import accel, config, embree4, embree4_scene
from raytrace.camera import CameraFrame, sample_offsets
from raytrace.framing import load_scene
from raytrace.geometry import build_meshes
from raytrace.testing.suite import CHECKOUT as ROOT
from raytrace.testing.suite import scene_files

pytestmark = pytest.mark.skipif(isinstance(embree4.load(), str), reason="no Embree 4 C API here")


def closed_meshes():
    """Closed meshes off the frame origin: an icosphere (many vertices of valence 5 and 6),
    a box (long diagonal edges, valence 4..6) and a 61-sided cylinder (thin fans at the caps)."""
    out = [trimesh.creation.icosphere(3), trimesh.creation.box((1.0, 1.0, 1.0)),
           trimesh.creation.cylinder(0.5, 1.5, sections=61)]
    for m in out:
        m.apply_translation((0.1234, -0.377, 0.05))
    return out


def edge_and_vertex_targets(mesh) -> np.ndarray:
    """Every vertex and points at fractions 1/10, 1/4, 1/3, 1/2, 9/10 of every edge."""
    v, e = mesh.vertices, mesh.edges_unique
    return np.concatenate([v] + [v[e[:, 0]] * (1 - f) + v[e[:, 1]] * f
                                 for f in (0.1, 0.25, 1 / 3, 0.5, 0.9)])


@pytest.mark.parametrize("mesh", closed_meshes(), ids=["icosphere", "box", "cylinder"])
def test_rays_at_edges_and_vertices_never_leak(mesh):
    """From points inside a closed mesh, every ray aimed exactly at one of its vertices or
    edges hits it: 0 leaks, primary (coherent) and shadow queries alike. (Without
    config.EMBREE_ROBUST about 6% of these rays leaked on the icosphere, measured on AVX-512.)"""
    engine = embree4.Embree4Accelerator([mesh])
    targets = edge_and_vertex_targets(mesh)
    rng = np.random.default_rng(7)
    for _ in range(4):
        centre = mesh.centroid + rng.normal(size=3) * 0.02
        d = targets - centre
        dist = np.linalg.norm(d, axis=1)
        d = (d / dist[:, None]).astype(np.float32)
        o = np.asarray(centre - engine.origin, np.float32)[None]
        for coherent in (False, True):
            hits = engine.intersect(o, d, coherent=coherent)
            assert (hits.geom < 0).sum() == 0, f"{(hits.geom < 0).sum()} of {len(d)} rays leaked"
        blocked = engine.occluded(np.repeat(o, len(d), axis=0), d, dist * 2.0, coherent=True)
        assert blocked.all(), f"{(~blocked).sum()} of {len(d)} shadow rays leaked"


@pytest.mark.parametrize("scene_file", scene_files(), ids=[p.stem for p in scene_files()])
def test_same_hits_as_embreex(scene_file):
    """Camera rays (160x120, 4 jittered samples) hit the same object and triangle through both
    paths, on all but 1e-4 of the rays (only exact edge cases may differ between Embree's ISA
    paths), with u, v within 1e-5 and t within 1e-5 relative."""
    scene = load_scene(scene_file)
    meshes = build_meshes(scene)
    fast = embree4.Embree4Accelerator(meshes)
    slow = accel.Accelerator(meshes, fast.origin)
    frame = CameraFrame.from_camera(scene.camera, 160, 120)
    pixels = np.arange(160 * 120)
    d = frame.directions(pixels, sample_offsets(pixels, 4).reshape(-1, 2), np.float32, 4)
    o = np.asarray(frame.origin - fast.origin, np.float32)[None]
    a, b = fast.intersect(o, d, coherent=True), slow.intersect(np.repeat(o, len(d), axis=0), d)
    same = (a.geom == b.geom) & (a.prim == b.prim)
    assert (~same).sum() <= 1e-4 * len(d)
    both = same & (a.geom >= 0)
    assert both.sum() > 0.05 * len(d)
    np.testing.assert_allclose(a.u[both], b.u[both], rtol=0, atol=1e-5)
    np.testing.assert_allclose(a.v[both], b.v[both], rtol=0, atol=1e-5)
    np.testing.assert_allclose(a.t[both], b.t[both], rtol=1e-5)
    assert np.isinf(a.t[a.geom < 0]).all()
    # shadow rays toward a fixed direction from the hits: the same answers
    p = (o + d * a.t[:, None])[both]
    norm = np.float32(np.linalg.norm([0.3, 0.9, 0.3]))
    l = np.array([[0.3, 0.9, 0.3]], np.float32) / norm  # noqa: E741 (light vector)
    origins = (p + 1e-3 * l).astype(np.float32)
    mismatch = (fast.occluded(origins, l, coherent=True) != slow.occluded(origins, l)).sum()
    assert mismatch <= 1e-4 * len(origins)


def test_build_qualities_find_the_same_hits():
    """config.EMBREE_BUILD_QUALITY changes how Embree builds its BVH (at "low" one per mesh, from
    Morton codes, and one over them), not what a ray hits: on rays toward random points of
    three meshes (one box behind the others), low, medium and high give the same object,
    triangle, u, v and t, bit for bit, and the same shadow answers."""
    meshes = closed_meshes()
    meshes[1] = meshes[1].copy()
    meshes[1].apply_translation((0.0, 0.0, -2.0))
    engines = {q: embree4.Embree4Accelerator(meshes, quality=q) for q in embree4.BUILD_QUALITY}
    rng = np.random.default_rng(11)
    o = np.asarray([[0.2, 0.1, 4.0]], np.float32) - engines["low"].origin.astype(np.float32)
    d = rng.normal((0.0, 0.0, -1.0), 0.25, (4096, 3))
    d = (d / np.linalg.norm(d, axis=1)[:, None]).astype(np.float32)
    hits = {q: e.intersect(o, d, coherent=True) for q, e in engines.items()}
    assert 0.2 * len(d) < (hits["low"].geom >= 0).sum() < len(d)
    blocked = {q: e.occluded(np.repeat(o, len(d), axis=0), d) for q, e in engines.items()}
    for q in ("medium", "high"):
        for name in ("geom", "prim", "u", "v", "t"):
            np.testing.assert_array_equal(getattr(hits[q], name), getattr(hits["low"], name))
        np.testing.assert_array_equal(blocked[q], blocked["low"])


def test_bounded_shadow_rays():
    """occluded() stops at max_distance: a wall 2 away blocks a ray allowed 3, not one allowed 1."""
    wall = trimesh.creation.box((10.0, 10.0, 0.1))
    wall.apply_translation((0, 0, 2.0))
    engine = embree4.Embree4Accelerator([wall])
    o = np.asarray([[0, 0, 0]] * 2, np.float32) - engine.origin.astype(np.float32)
    d = np.asarray([[0, 0, 1]], np.float32)
    assert engine.occluded(o, d, np.array([3.0, 1.0])).tolist() == [True, False]
    assert engine.occluded(o, d).tolist() == [True, True]


def test_geom_id_is_the_object_index_even_after_an_empty_mesh():
    a, b = trimesh.creation.box((1, 1, 1)), trimesh.creation.box((1, 1, 1))
    b.apply_translation((3, 0, 0))
    empty = trimesh.Trimesh(np.zeros((0, 3)), np.zeros((0, 3), np.int64))
    engine = embree4.Embree4Accelerator([a, empty, b], origin=(0.0, 0.0, 0.0))
    o = np.asarray([[0, 0, 5], [3, 0, 5]], np.float32) - engine.origin.astype(np.float32)
    hits = engine.intersect(o, np.asarray([[0, 0, -1]] * 2, np.float32))
    assert hits.geom.tolist() == [0, 2]
    np.testing.assert_allclose(hits.t, [4.5, 4.5], rtol=1e-6)


def test_fallback_to_embreex(monkeypatch):
    box = trimesh.creation.box((1, 1, 1))
    assert accel.build([box]).path == "embree4"
    monkeypatch.setenv("RAYTRACE_RAYS", "embreex")
    engine = accel.build([box])
    assert engine.path == "embreex" and engine.description.endswith("RAYTRACE_RAYS=embreex)")
    monkeypatch.delenv("RAYTRACE_RAYS")
    monkeypatch.setattr(embree4_scene, "_LIBRARY", ["libembree4.so lacks rtcIntersect16"])
    engine = accel.build([box])
    assert engine.path == "embreex" and "lacks rtcIntersect16" in engine.description


_CACHE_PROBE = """
import numpy as np, trimesh
from raytrace import embree4, kernels
engine = embree4.Embree4Accelerator([trimesh.creation.box((1, 1, 1))])
h = engine.intersect(np.asarray([[0, 0, 3]], np.float32), np.asarray([[0, 0, -1]] * 3, np.float32),
                     coherent=True)
b = engine.occluded(np.asarray([[0, 0, 3]] * 3, np.float32), np.asarray([[0, 0, -1]], np.float32),
                    coherent=True)
assert h.geom.tolist() == [0, 0, 0] and b.all()
queries = (embree4.intersect_rays, embree4.occluded_rays)
misses = sum(sum(f.stats.cache_misses.values()) for f in queries)
hits = sum(sum(f.stats.cache_hits.values()) for f in queries)
print(hits, misses)
"""


def test_kernels_load_from_cache_in_a_new_process():
    """The function addresses are run-time arguments, so the compiled kernels are cached on
    disk and a second process loads them (cache hits, no misses) and gets the right hits,
    although the library sits at another address there."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    runs = [subprocess.run([sys.executable, "-c", _CACHE_PROBE], capture_output=True, text=True,
                           env=env, cwd=ROOT, timeout=300) for _ in range(2)]
    for r in runs:
        assert r.returncode == 0, r.stderr
    hits, misses = map(int, runs[1].stdout.split())
    assert (hits, misses) == (2, 0)


def test_config_names_a_packet_width_the_library_has():
    assert config.EMBREE_PACKET in embree4.WIDTHS
    assert config.EMBREE_BUILD_QUALITY in embree4.BUILD_QUALITY
