"""The renderer against closed-form images: a sphere under directional lights, ambient-only,
two-sided lighting, and the shadow a sphere casts on a plane."""

import numpy as np
import pytest

from raytrace import render
from raytrace.analytic import analytic_render, edge_mask
from raytrace.framing import scene_from_dict
from raytrace.testing.scenes import sphere_on_plane

# The bar: pixels away from the silhouette within 0.5% for a fine icosphere. Relative
# error is taken against max(value, 0.02) so the near-black terminator band is held to an
# absolute 1e-4 instead of an unbounded ratio.
REL_TOL = 0.005
REL_FLOOR = 0.02


def sphere_scene(**material):
    mat = {"diffuse": [0.8, 0.3, 0.2], "specular": 0.0, "exponent": 40}
    mat.update(material)
    return {
        "camera": {"position": [0, 0.8, 4], "look_at": [0, 0, 0], "fov": 40},
        "image": {"width": 128, "height": 96},
        "ambient": [0.05, 0.05, 0.05],
        "lights": [{"direction": [-1, -1.2, -0.8], "color": [1.0, 0.9, 0.8], "shadows": True},
                   {"direction": [1, -0.2, -0.3], "color": [0.2, 0.3, 0.4], "shadows": False}],
        "materials": {"m": mat},
        "objects": [{"shape": "sphere", "radius": 1, "subdivisions": 6, "material": "m"}],
    }


def assert_matches_closed_form(data):
    scene = scene_from_dict(data)
    image = render(scene)
    truth = analytic_render(scene)
    away = ~edge_mask(scene)
    assert away.sum() > 0.5 * away.size
    rel = np.abs(image - truth) / np.maximum(truth, REL_FLOOR)
    worst = rel[away].max()
    assert worst <= REL_TOL, f"max relative error {worst:.4%} away from edges"
    return image, truth, away


@pytest.mark.parametrize("material", [
    {},                                                       # Lambert + ambient
    {"specular": 0.6, "highlight": "blinn-phong"},
    {"specular": [0.5, 0.6, 0.7], "highlight": "phong", "exponent": 12},
    {"specular": 1.0, "highlight": "blinn-phong", "exponent": 200},
], ids=["lambert", "blinn-phong", "phong", "blinn-phong-sharp"])
def test_sphere_matches_closed_form(material):
    image, truth, away = assert_matches_closed_form(sphere_scene(**material))
    # the image really is lit and shaded, not a constant
    assert truth[away].max() > 0.5 and truth[away].min() < 0.1


def test_highlight_sits_where_the_half_vector_says():
    data = sphere_scene(specular=1.0, exponent=500, highlight="blinn-phong")
    data["lights"] = [{"direction": [-1, -1.2, -0.8], "shadows": False}]
    data["ambient"] = 0
    data["materials"]["m"]["diffuse"] = 0.0
    scene = scene_from_dict(data)
    image = render(scene)
    # the brightest pixel is where n = h for the eye and the light
    from raytrace.camera import CameraFrame
    frame = CameraFrame.from_camera(scene.camera, 128, 96)
    l = -np.array([-1, -1.2, -0.8]) / np.linalg.norm([-1, -1.2, -0.8])  # noqa: E741 (light vector)
    point = np.zeros(3)
    for _ in range(20):   # fixed point: n(p) = h(p) on the unit sphere
        e = frame.origin - point
        h = l + e / np.linalg.norm(e)
        point = h / np.linalg.norm(h)
    expected = frame.project(point[None])[0]
    y, x = np.unravel_index(np.argmax(image.sum(axis=2)), image.shape[:2])
    assert abs(x + 0.5 - expected[0]) <= 1.0 and abs(y + 0.5 - expected[1]) <= 1.0


def test_ambient_only_is_exactly_c_r_times_c_a():
    data = sphere_scene()
    data["lights"] = []
    data["ambient"] = [0.2, 0.4, 0.6]
    data["image"]["background"] = [0.0, 0.0, 1.0]
    scene = scene_from_dict(data)
    image = render(scene)
    truth = analytic_render(scene)
    hit = np.isclose(truth, np.array([0.8 * 0.2, 0.3 * 0.4, 0.2 * 0.6])).all(axis=2)
    miss = np.isclose(truth, [0, 0, 1]).all(axis=2)
    assert hit.sum() > 1000 and miss.sum() > 1000 and (hit | miss).all()
    away = ~edge_mask(scene)
    np.testing.assert_allclose(image[away], truth[away], rtol=1e-6)


def backlit_plane(two_sided: bool, specular=0.0):
    """A plane facing the camera, lit only from behind it."""
    return {
        "camera": {"position": [0, 0, 3], "look_at": [0, 0, 0], "fov": 30},
        "image": {"width": 64, "height": 48},
        "ambient": [0.1, 0.1, 0.1],
        "lights": [{"direction": [0.3, 0.2, 1.0], "color": [1.0, 0.5, 0.25]}],
        "materials": {"m": {"diffuse": [0.5, 0.6, 0.7], "two_sided": two_sided,
                            "specular": specular, "exponent": 8}},
        "objects": [{"shape": "plane", "center": [0, 0, 0], "normal": [0, 0, 1], "size": 10,
                     "material": "m"}],
    }


def test_two_sided_lights_the_back_with_abs_n_dot_l():
    l = -np.array([0.3, 0.2, 1.0]) / np.linalg.norm([0.3, 0.2, 1.0])  # noqa: E741 (light vector)
    cos = abs(l[2])                                   # |n·l| with n = +z
    c_r, c_l = np.array([0.5, 0.6, 0.7]), np.array([1.0, 0.5, 0.25])
    one = render(scene_from_dict(backlit_plane(False)))
    two = render(scene_from_dict(backlit_plane(True)))
    np.testing.assert_allclose(one, np.broadcast_to(c_r * 0.1, one.shape), rtol=1e-6)
    np.testing.assert_allclose(two, np.broadcast_to(c_r * (0.1 + c_l * cos), two.shape), rtol=1e-5)


def test_two_sided_highlight_comes_from_the_mirrored_light():
    scene = scene_from_dict(backlit_plane(True, specular=0.5))
    image = render(scene)
    truth = analytic_render(scene)
    np.testing.assert_allclose(image, truth, rtol=2e-4, atol=1e-5)
    base = render(scene_from_dict(backlit_plane(True)))
    assert (image - base).max() > 0.05                # the mirrored light has its highlight


def shadow_scene():
    """A sphere hovering 0.2 over a plane, one directional light casting its shadow."""
    return sphere_on_plane(160, 120, ambient=[0.1, 0.1, 0.1], camera=((0, 3, 6), (0, 0, 0), 45),
                           center=(0, 0.2, 0), sphere={"subdivisions": 6, "material": "ball"},
                           floor=(0, -1, 0), plane_size=12, plane_normal=None,
                           plane_material="ground",
                           lights=[{"direction": [-0.5, -1.0, -0.3], "shadows": True}],
                           materials={"ball": {"diffuse": [0.7, 0.7, 0.7], "specular": 0.3},
                                      "ground": {"diffuse": [0.5, 0.5, 0.5]}})


def test_sphere_shadow_on_plane_is_where_the_analytic_shadow_is():
    scene = scene_from_dict(shadow_scene())
    image = render(scene)
    truth = analytic_render(scene)
    away = ~edge_mask(scene)
    ambient_only = np.isclose(truth, 0.5 * 0.1).all(axis=2)   # the ground in shadow
    assert ambient_only.sum() > 300, "the scene must show a sizeable shadow"
    # in shadow exactly where the closed form says, away from the edges
    got_shadow = np.isclose(image, 0.5 * 0.1, rtol=1e-5).all(axis=2)
    assert (got_shadow[away] == ambient_only[away]).all()
    rel = np.abs(image - truth) / np.maximum(truth, REL_FLOOR)
    assert rel[away].max() <= REL_TOL


def test_shadows_off_removes_the_shadow_only():
    data = shadow_scene()
    data["lights"][0]["shadows"] = False
    scene = scene_from_dict(data)
    image = render(scene)
    truth = analytic_render(scene)
    away = ~edge_mask(scene)
    assert not np.isclose(truth, 0.05).all(axis=2).any()
    rel = np.abs(image - truth) / np.maximum(truth, REL_FLOOR)
    assert rel[away].max() <= REL_TOL
