"""The compiled tile pipeline (raytrace/tile.py) against the per-stage pipeline it replaces
(render.render_tile's NumPy-level stages, whose kernels tests/test_kernels.py holds to
shading.py) and lights.light_incidence; and its bookkeeping (counters, stage times, which
path ran, any thread count and tile size giving the same image)."""

from __future__ import annotations

import importlib

import numpy as np
import pytest

from raytrace import config, embree4
from raytrace.framing import scene_from_dict
from raytrace.lights import light_incidence
from raytrace.pipeline.fused import fused_reason
from raytrace.pipeline.options import RenderOptions, RenderStats
from raytrace.pipeline.prepare import prepare
from raytrace.pipeline.render import render
from raytrace.pipeline.tiles import block_order
from raytrace.scene.model import Light

fused_module = importlib.import_module("raytrace.pipeline.fused")
pytestmark = pytest.mark.skipif(isinstance(embree4.load(), str), reason="no Embree 4 C API here")

# float32 ulps between the two pipelines' pixels (the same kernels on the same float32 inputs:
# bit-identical where the compiler makes the same code; point lights' l and c_l are computed
# in compiled code instead of NumPy)
ULPS = 4


def scene(**over):
    base = {
        "camera": {"position": [0.3, 1.2, 4], "look_at": [0, 0.2, 0], "fov": 40},
        "image": {"width": 48, "height": 36, "samples": 4, "background": [0.1, 0.2, 0.3]},
        "ambient": [0.05, 0.05, 0.05],
        "lights": [{"type": "directional", "direction": [-0.4, -1, -0.3], "intensity": 0.8},
                   {"type": "point", "position": [1.5, 2, 1.5], "intensity": 6,
                    "color": [1, 0.9, 0.8]},
                   {"type": "spot", "position": [-1.5, 2.5, 1], "direction": [1.5, -2.3, -1],
                    "intensity": 9, "inner_angle": 15, "outer_angle": 30, "shadows": False}],
        "materials": {"shiny": {"diffuse": [0.7, 0.3, 0.2], "specular": 0.5, "exponent": 40},
                      "phong": {"diffuse": [0.2, 0.6, 0.3], "specular": [0.4, 0.4, 0.2],
                                "exponent": 12, "highlight": "phong"},
                      "both": {"diffuse": 0.6, "two_sided": True}},
        "objects": [{"shape": "sphere", "center": [0, 0.5, 0], "radius": 0.6, "subdivisions": 3,
                     "material": "shiny"},
                    {"shape": "sphere", "center": [1.1, 0.3, -0.4], "radius": 0.35,
                     "subdivisions": 1, "material": "phong", "normals": "flat"},
                    {"shape": "plane", "center": [0, -0.1, 0], "size": 6, "material": "both"}],
    }
    base.update(over)
    return scene_from_dict(base)


def per_stage(monkeypatch):
    monkeypatch.setattr(fused_module, "fused_reason", lambda prepared, options: "forced")


def assert_within_ulps(a, b, ulps=ULPS):
    tol = ulps * np.finfo(np.float32).eps * np.maximum(1.0, np.abs(b))
    assert np.all(np.abs(a.astype(np.float64) - b) <= tol), float(np.abs(a - b).max())


SCENES = {
    "three lights, 4 spp": scene(),
    "1 spp": scene(image={"width": 50, "height": 37, "samples": 1}),
    "9 spp": scene(image={"width": 20, "height": 14, "samples": 9}),
    "no shadows": scene(lights=[{"type": "point", "position": [1, 2, 2], "intensity": 5,
                                 "shadows": False}]),
    "ambient only": scene(lights=[]),
    "adaptive": scene(image={"width": 40, "height": 30, "samples": 16, "adaptive": True}),
}


@pytest.mark.parametrize("name", SCENES)
def test_compiled_tiles_match_the_per_stage_pipeline(name, monkeypatch):
    s = SCENES[name]
    prepared = prepare(s)
    assert fused_reason(prepared, RenderOptions()) is None
    fast_stats, slow_stats = RenderStats(), RenderStats()
    fast = render(s, prepared=prepared, stats=fast_stats)
    per_stage(monkeypatch)
    slow = render(s, prepared=prepared, stats=slow_stats)
    assert np.isfinite(fast).all()
    assert_within_ulps(fast, slow)
    assert fast_stats.rays == slow_stats.rays
    assert fast_stats.work == slow_stats.work
    assert "one compiled call per tile" in fast_stats.path
    assert "per-stage pipeline" in slow_stats.path
    assert set(fast_stats.seconds) == {"rays", "intersect", "surface", "shade", "shadow", "film"}


def test_stage_times_sample_every_stage(monkeypatch):
    # the cycle counter is read on one packet in tile.TIMED_EVERY: every stage still gets time
    # on a scene whose rays hit, shade and cast shadows (tiles of a few packets and of many)
    for tile_rays in (config.FUSED_TILE_RAYS, 64):
        monkeypatch.setattr(config, "FUSED_TILE_RAYS", tile_rays)
        stats = RenderStats()
        render(scene(), stats=stats, threads=1)
        assert stats.rays["shadow"] > 0
        assert all(t > 0 for t in stats.seconds.values()), stats.seconds


def test_same_image_for_any_thread_count_and_tile_size(monkeypatch):
    s = scene()
    prepared = prepare(s)
    a = render(s, prepared=prepared, threads=1)
    b = render(s, prepared=prepared, threads=2)
    monkeypatch.setattr(config, "FUSED_TILE_RAYS", 64)
    c = render(s, prepared=prepared, threads=2)
    assert np.array_equal(a, b) and np.array_equal(a, c)


@pytest.mark.parametrize("options, aovs, reason", [
    (RenderOptions(dtype=np.float64), (), "float64"),
    (RenderOptions(), ("depth",), "AOVs/alpha"),
])
def test_rare_features_stay_on_the_per_stage_path_and_say_so(options, aovs, reason):
    s = scene(image={"width": 16, "height": 12, "samples": 1, "aovs": list(aovs)})
    prepared = prepare(s)
    stats = RenderStats()
    render(s, options=options, prepared=prepared, stats=stats)
    assert fused_reason(prepared, options) == reason
    assert stats.path.endswith(f"per-stage pipeline ({reason})")


def test_light_at_is_light_incidence():
    from raytrace.pipeline.tile_kernel import DIRECTIONAL, POINT, SPOT, light_at

    rng = np.random.default_rng(5)
    p = rng.normal(size=(300, 3))
    lights = [Light(type="point", position=(0.5, 2.0, -1.0), intensity=3.0, color=(1.0, 0.5, 0.25)),
              Light(type="spot", position=(0.1, 3.0, 0.2), direction=(0.1, -1.0, 0.05),
                    intensity=2.0, inner_angle=40.0, outer_angle=70.0),
              Light(type="spot", position=(0.1, 3.0, 0.2), direction=(0.1, -1.0, 0.05),
                    intensity=2.0, inner_angle=50.0, outer_angle=50.0)]
    for light in lights:
        l_ref, _, c_ref = light_incidence(light, p)
        kind = POINT if light.type == "point" else SPOT
        axis = np.asarray(light.direction) / np.linalg.norm(light.direction)
        color = np.asarray(light.color) * light.intensity
        cosines = (np.cos(np.radians(light.outer_angle)), np.cos(np.radians(light.inner_angle)))
        got = np.array([light_at(kind, *light.position, *axis, *color, *cosines, *q) for q in p])
        np.testing.assert_allclose(got[:, :3], l_ref, rtol=0, atol=1e-15)
        np.testing.assert_allclose(got[:, 3:], np.broadcast_to(c_ref, p.shape), rtol=1e-13,
                                   atol=1e-15)
        if light.type == "spot":
            assert 0 < (got[:, 3] == 0).sum() < len(p)     # some points outside the cone
    assert (light_at(DIRECTIONAL, 0.0, 1.0, 0.0, 0, 0, 0, 0.5, 0.5, 0.5, 0, 0, 9.0, 9.0, 9.0)
            == (0, 1, 0, 0.5, 0.5, 0.5))


def test_block_order_is_a_permutation_of_4x4_blocks():
    order = block_order(10, 7)
    assert sorted(order.tolist()) == list(range(70))
    y, x = np.divmod(order[:16], 10)
    assert set(x.tolist()) == {0, 1, 2, 3} and set(y.tolist()) == {0, 1, 2, 3}
    # the definition: sorted by (block row, block column, row in block, column in block)
    for w, h in [(1, 1), (10, 7), (5, 3), (3, 17), (4, 4), (17, 9), (640, 480)]:
        y, x = np.divmod(np.arange(w * h, dtype=np.int64), w)
        expected = np.lexsort((x % 4, y % 4, x // 4, y // 4))
        got = block_order(w, h)
        assert np.array_equal(got, expected), (w, h)
        assert got.dtype == np.int64 and got.flags.writeable and got.flags.c_contiguous


def test_info_names_the_ray_path_and_pipeline(monkeypatch):
    from raytrace.pipeline.info import scene_info

    s = scene(image={"width": 16, "height": 12, "samples": 1})
    assert scene_info(prepare(s))["plan"]["ray_path"] == (
        f"embree4 (Embree 4 C API, packets of {config.EMBREE_PACKET}); one compiled call per tile")
    monkeypatch.setenv("RAYTRACE_RAYS", "embreex")
    path = scene_info(prepare(s))["plan"]["ray_path"]
    assert path.startswith("embreex") and path.endswith("per-stage pipeline (embreex ray path)")


_FORK_PROBE = """
import os, sys
from raytrace import prepare, render
from raytrace import load_scene
scene = load_scene(sys.argv[1]).with_image(width=64, height=48)
prepared = prepare(scene)
before = render(scene, prepared=prepared, threads=2)
pid = os.fork()
if pid == 0:
    os._exit(0 if (render(scene, prepared=prepared, threads=2) == before).all() else 3)
print(os.waitstatus_to_exitcode(os.waitpid(pid, 0)[1]))
"""


def test_a_forked_child_renders_with_its_own_thread_pool():
    """The pool is per process: a child forked after a render (multiprocessing's fork) has
    none of the parent's threads, and must not wait on them."""
    import subprocess
    import sys

    from raytrace.testing.suite import CHECKOUT as ROOT
    from raytrace.testing.suite import SCENES

    r = subprocess.run([sys.executable, "-c", _FORK_PROBE, str(SCENES / "sphere.yaml")],
                       capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["0"]


def test_non_finite_values_are_zeroed_and_reported_once_per_frame(caplog):
    # c_r c_l = 1e30 * 1e30 overflows float32 in the lit red channel: each such value becomes 0,
    # and the frame's tiles (16 here, on 2 threads) report their sum in one warning
    s = scene(lights=[{"type": "directional", "direction": [-0.4, -1, -0.3], "intensity": 1e30}],
              materials={"shiny": {"diffuse": [1e30, 0.3, 0.2]}, "phong": {"diffuse": 0.5},
                         "both": {"diffuse": 0.6}})
    with caplog.at_level("WARNING", logger="raytrace"):
        image = render(s, threads=2)
    assert np.isfinite(image).all()
    zeroed = int((image == 0).sum())
    assert zeroed > 0 and (image[..., 1:] > 0).all()         # only the overflowing channel
    messages = [r.getMessage() for r in caplog.records if "non-finite" in r.getMessage()]
    assert messages == [f"replaced {zeroed} non-finite pixel values with 0 (please report this "
                        "scene)"]


def test_fused_group_tiles_cover_each_group_once_in_whole_packets(monkeypatch):
    from raytrace.pipeline.tiles import fused_group_tiles

    groups = [(30000, 1), (909, 4), (75, 9), (3, 16)]
    tiles = fused_group_tiles(groups, workers=2)
    for g, (n, samples) in enumerate(groups):
        spans = sorted((s, e) for gg, s, e, k in tiles if gg == g and k == samples)
        assert spans[0][0] == 0 and spans[-1][1] == n     # no gap or overlap below
        assert all(a[1] == b[0] for a, b in zip(spans[:-1], spans[1:], strict=True))
        # every tile but a group's last holds whole packets of 16 rays
        assert all((e - s) * samples % config.EMBREE_PACKET == 0 for s, e in spans[:-1])
    # a refining pass of 909 pixels x 4 is cut for both threads; enough tiles to balance
    assert sum(1 for t in tiles if t[0] == 1) >= 2
    assert len(tiles) >= 2 * config.FUSED_TILES_PER_THREAD
    rays = [(e - s) * k for _, s, e, k in tiles]
    assert rays == sorted(rays, reverse=True)                           # the largest first
    # guided: a whole frame's tiles shrink towards the end, none over a quarter (2 threads) of
    # the rays from it on (rounded up to a packet) unless at the 1,024-ray floor
    rays = [(e - s) * k for _, s, e, k in fused_group_tiles([(307200, 1)], workers=2)]
    assert max(rays) == config.FUSED_TILE_RAYS and rays[-1] <= config.FUSED_MIN_TILE_RAYS
    assert all(r <= max(config.FUSED_MIN_TILE_RAYS, -(-sum(rays[i:]) // 4) + 15)
               for i, r in enumerate(rays))


def test_run_tiles_keeps_order_works_on_the_caller_and_stops_at_an_error():
    import threading
    import time

    from raytrace.pipeline.tiles import run_tiles

    ran = []

    def square(t):
        ran.append(threading.get_ident())
        time.sleep(0.001)        # both threads get tiles
        return t * t

    assert run_tiles(square, list(range(40)), 2) == [t * t for t in range(40)]
    assert threading.get_ident() in ran and len(set(ran)) == 2     # the caller and one helper

    started = []

    def fails(t):
        started.append(t)
        if t == 3:
            raise ValueError("tile 3")
        time.sleep(0.001)
        return t

    with pytest.raises(ValueError, match="tile 3"):
        run_tiles(fails, list(range(200)), 2)
    assert len(started) < 20          # the tiles after the error were dropped, not run
