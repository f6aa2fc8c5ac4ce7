"""The shading functions against values worked out by hand (independent of analytic.py, which
shares these functions with the renderer)."""

import math

import numpy as np

from raytrace.shading import blinn_phong, combine, lambert, phong


def unit_at(deg):
    """Unit vector in the xz-plane at ``deg`` degrees from +z toward +x."""
    a = math.radians(deg)
    return np.array([[math.sin(a), 0.0, math.cos(a)]])


N = np.array([[0.0, 0.0, 1.0]])


def test_lambert_is_clamped_cosine():
    assert lambert(np.array([0.5, -0.5, 0.0]))[0] == 0.5
    assert lambert(np.array([-0.5]))[0] == 0.0


def test_phong_mirror_direction():
    # light 30° on one side, eye 30° on the other: the eye sits on r, so e·r = 1
    assert math.isclose(phong(N, unit_at(-30), unit_at(30), 50)[0], 1.0, rel_tol=1e-12)
    # eye 10° from the mirror direction: (cos 10°)^p
    assert math.isclose(phong(N, unit_at(-20), unit_at(30), 50)[0],
                        math.cos(math.radians(10)) ** 50, rel_tol=1e-9)
    # eye on the light's side, 60° from r: (cos 60°)^2 = 0.25
    assert math.isclose(phong(N, unit_at(30), unit_at(30), 2)[0], 0.25, rel_tol=1e-9)
    # e·r < 0 is clamped to 0
    assert phong(N, unit_at(80), unit_at(60), 3)[0] == 0.0


def test_blinn_phong_half_vector():
    # h halfway between eye at -20° and light at 40° is at +10°: (n·h)^p = cos(10°)^p
    assert math.isclose(blinn_phong(N, unit_at(-20), unit_at(40), 64)[0],
                        math.cos(math.radians(10)) ** 64, rel_tol=1e-9)
    # eye and light together at 50°: h = l, (cos 50°)^3
    assert math.isclose(blinn_phong(N, unit_at(50), unit_at(50), 3)[0],
                        math.cos(math.radians(50)) ** 3, rel_tol=1e-9)


def test_blinn_phong_is_zero_where_e_plus_l_vanishes():
    e = unit_at(30)
    s = blinn_phong(N, e, -e, 10)
    assert s[0] == 0.0 and np.isfinite(s).all()


def test_exponent_zero_gives_one_and_tiny_exponent_is_finite():
    assert blinn_phong(N, unit_at(-20), unit_at(40), 0)[0] == 1.0
    assert 0.99 < blinn_phong(N, unit_at(-20), unit_at(40), 1e-3)[0] <= 1.0


def test_combine_is_the_textbook_sum():
    c = combine(np.array([[0.5, 0.2, 0.1]]), np.array([0.1, 0.1, 0.1]), np.array([[0.6, 0.6, 0.6]]),
                np.array([[0.3, 0.3, 0.3]]), np.array([[2.0, 1.0, 0.0]]))
    np.testing.assert_allclose(c, [[0.5 * 0.7 + 0.6, 0.2 * 0.7 + 0.3, 0.1 * 0.7]])
