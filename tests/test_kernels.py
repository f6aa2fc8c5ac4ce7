"""The compiled per-hit kernels (raytrace/kernels.py) against shading.py's NumPy reference
functions and closed forms, and the float64 path (RenderOptions.dtype)."""

from __future__ import annotations

import numpy as np
import pytest

from raytrace import kernels
from raytrace.accel import Hits
from raytrace.framing import scene_from_dict
from raytrace.pipeline.options import RenderOptions
from raytrace.pipeline.prepare import prepare
from raytrace.pipeline.render import render
from raytrace.shading import blinn_phong, phong, power
from raytrace.surface import surface_interaction


def unit(a):
    return a / np.linalg.norm(a, axis=-1, keepdims=True)


def random_frames(m, seed=1):
    rng = np.random.default_rng(seed)
    n = unit(rng.normal(size=(m, 3)))
    e = unit(n + rng.normal(size=(m, 3)) * 0.8)        # mostly in front of the surface
    l = unit(rng.normal(size=(m, 3)))  # noqa: E741 (light vector)
    return n, e, l


@pytest.mark.parametrize("exponent", [0.0, 1.0, 7.0, 64.0, 12.5, 1000.0])
@pytest.mark.parametrize("model", ["blinn-phong", "phong"])
def test_accumulate_matches_the_reference_shading(exponent, model):
    m = 4000
    n, e, l = random_frames(m)  # noqa: E741 (light vector)
    c_l = np.random.default_rng(2).uniform(0.2, 2.0, size=(m, 3))
    two_sided = np.array([False, True])
    mat = (np.arange(m) % 2).astype(np.int32)          # odd hits two-sided
    cos, flip = np.empty(m), np.empty(m, bool)
    none3 = np.empty((0, 3), np.float32)
    kernels.facing(n, n, n, np.zeros(m), l, mat, two_sided, False, cos, flip, none3, none3,
                   np.empty(0, np.intp))
    ndl = (n * l).sum(axis=1)
    expect_flip = (ndl < 0) & (mat == 1)
    # the flip is the sign of a dot product: compared exactly only where it is clear of rounding
    clear = np.abs(ndl) > 1e-12
    assert clear.sum() >= m - 2
    np.testing.assert_array_equal(flip[clear], expect_flip[clear])
    np.testing.assert_allclose(cos, np.where(expect_flip, -ndl, ndl), rtol=0, atol=1e-12)

    visible = cos > 0
    irr, hl = np.zeros((m, 3)), np.zeros((m, 3))
    count = kernels.accumulate(visible, cos, flip, l, c_l, n, e, mat, np.array([True, True]),
                               np.array([exponent, exponent]), np.array([model == "phong"] * 2),
                               irr, hl)
    assert count == visible.sum()
    l_eff = np.where(flip[:, None], -l, l)
    s = (phong if model == "phong" else blinn_phong)(n, e, l_eff, exponent)
    np.testing.assert_allclose(irr, c_l * np.where(visible, cos, 0)[:, None], rtol=1e-12,
                               atol=1e-15)
    np.testing.assert_allclose(hl, c_l * np.where(visible, s, 0)[:, None], rtol=1e-9, atol=1e-15)



def test_whole_number_power_is_exact_to_rounding():
    x = np.linspace(0.01, 1.0, 1000)
    for p in (0, 1, 2, 3, 17, 64, 65536):
        got = np.array([kernels._power(v, float(p)) for v in x])
        # squaring doubles a relative error: at most about p float64 roundings
        tol = max(1e-15, 2.3e-16 * p)
        np.testing.assert_allclose(got, x ** float(p), rtol=tol, atol=0)
        np.testing.assert_allclose(got, power(x, p), rtol=tol, atol=0)
    assert kernels._power(0.5, 2.5) == pytest.approx(0.5 ** 2.5, rel=1e-15)


def tilted_triangle_scene():
    return scene_from_dict({
        "camera": {"position": [0, 0, 3], "look_at": [0, 0, 0], "fov": 40},
        "image": {"width": 24, "height": 24},
        "lights": [{"type": "directional", "direction": [0.2, -0.3, -1]}],
        "materials": {"m": {"diffuse": 0.8, "specular": 0.3, "exponent": 20}},
        "objects": [{"shape": "sphere", "center": [0.1234567, -0.07654321, 0.0], "radius": 0.8,
                     "subdivisions": 2, "material": "m"}],
    })


def test_float64_positions_are_the_float64_barycentric_points():
    prepared = prepare(tilted_triangle_scene())
    geo = prepared.geometry
    m = 500
    rng = np.random.default_rng(3)
    prim = rng.integers(0, len(geo.faces), m).astype(np.int32)
    u, v = rng.uniform(0, 0.5, m).astype(np.float32), rng.uniform(0, 0.5, m).astype(np.float32)
    hits = Hits(np.zeros(m, np.int32), prim, u, v, np.ones(m, np.float32))
    d = unit(rng.normal(size=(m, 3)))
    rec = geo.records[prim].astype(np.float64)
    u64, v64 = u.astype(np.float64)[:, None], v.astype(np.float64)[:, None]
    exact = (1 - u64 - v64) * rec[:, 0:3] + u64 * rec[:, 3:6] + v64 * rec[:, 6:9]
    p64 = surface_interaction(geo, hits, d, dtype=np.float64).p
    p32 = surface_interaction(geo, hits, d.astype(np.float32), dtype=np.float32).p
    assert p64.dtype == np.float64 and p32.dtype == np.float32
    np.testing.assert_allclose(p64, exact, rtol=0, atol=1e-15)
    err32 = np.abs(p32 - exact).max()
    assert 0 < err32 < 1e-7                    # float32 storage: rounded, to half an ulp of ~1


def test_float64_render_differs_from_float32_by_rounding_only():
    scene = tilted_triangle_scene()
    prepared = prepare(scene)
    a = render(scene, options=RenderOptions(threads=1), prepared=prepared)
    b = render(scene, options=RenderOptions(threads=1, dtype=np.float64), prepared=prepared)
    assert not np.array_equal(a, b)           # the option is not ignored
    np.testing.assert_allclose(a, b, rtol=0, atol=2e-6)


def test_camera_cross_is_numpys_bit_for_bit():
    from raytrace.camera import _cross

    rng = np.random.default_rng(5)
    for _ in range(2000):
        a, b = rng.normal(size=3) * rng.uniform(1e-3, 1e3), rng.normal(size=3)
        assert np.array_equal(_cross(a, b), np.cross(a, b))
    x, y = np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])
    assert np.array_equal(_cross(x, y), [0.0, 0.0, 1.0])
    assert np.array_equal(_cross(y, x), [0.0, 0.0, -1.0])
