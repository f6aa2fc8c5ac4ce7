"""Issue 9 features, checked against closed forms: point and spot lights, materials from mesh
files, Gooch shading, exposure and display, alpha, AOVs, and ``raytrace info``."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from raytrace.camera import CameraFrame
from raytrace.render import render
from raytrace.scene import scene_from_dict

ROOT = Path(__file__).resolve().parents[1]
SCENES = ROOT / "scenes"


def floor_scene(lights, extra_objects=(), size=64, cam_height=4.0, material=None):
    """A camera straight above a large grey floor (y = 0), looking down."""
    return scene_from_dict({
        "camera": {"position": [0, cam_height, 0], "look_at": [0, 0, 0], "up": [0, 0, -1], "fov": 60},
        "image": {"width": size, "height": size},
        "materials": {"floor": material or {"diffuse": 0.5}},
        "lights": lights,
        "objects": [{"shape": "plane", "center": [0, 0, 0], "normal": [0, 1, 0], "size": 6,
                     "material": "floor"}, *extra_objects],
    })


def floor_points(scene):
    """World positions (H, W, 3) where each pixel-centre ray meets the plane y = 0."""
    w, h = scene.image.width, scene.image.height
    frame = CameraFrame.from_camera(scene.camera, w, h)
    d = frame.directions(np.arange(w * h), np.full((w * h, 2), 0.5))
    t = -frame.origin[1] / d[:, 1]
    return (frame.origin + t[:, None] * d).reshape(h, w, 3)


# --- point and spot lights ----------------------------------------------------------------------

def test_point_light_inverse_square_on_a_plane():
    light = np.array([0.3, 1.5, -0.2])
    scene = floor_scene([{"type": "point", "position": light.tolist(), "intensity": 4.0}])
    image = render(scene, threads=1)
    p = floor_points(scene)
    to_light = light - p
    d = np.linalg.norm(to_light, axis=-1)
    # Lambert under a point light: c_r I cos(theta) / d^2, cos(theta) = h / d
    expected = 0.5 * 4.0 * light[1] / d ** 3
    np.testing.assert_allclose(image[..., 0], expected, rtol=2e-5, atol=1e-7)
    assert image[..., 0].max() / image[..., 0].min() > 3      # the falloff is really in view


def test_point_light_shadow_rays_stop_at_the_light():
    # A ceiling through the light and a second one above it: neither lies between the floor
    # and the light, so the floor is lit as if they were absent. A card below the light shadows.
    light = [0.0, 1.5, 0.0]
    ceiling = {"shape": "plane", "center": [0, 1.5, 0], "normal": [0, -1, 0], "size": 100}
    above = {"shape": "plane", "center": [0, 2.0, 0], "normal": [0, -1, 0], "size": 100}
    base = render(floor_scene([{"type": "point", "position": light}], cam_height=1.4), threads=1)
    covered = render(floor_scene([{"type": "point", "position": light}], [ceiling, above],
                                 cam_height=1.4), threads=1)
    np.testing.assert_array_equal(covered, base)
    card = {"shape": "plane", "center": [0, 0.5, 0], "normal": [0, 1, 0], "size": 0.2}
    shadowed = render(floor_scene([{"type": "point", "position": light}], [card], cam_height=3.0),
                      threads=1)
    scene = floor_scene([{"type": "point", "position": light}], cam_height=3.0)
    p = floor_points(scene)
    # The card (|x|,|z| < 0.1 at y = 0.5) shadows floor points with |x|,|z| < 0.1 * 1.5 / 1.0
    # (similar triangles); the card itself is seen where |x|,|z| < 0.1 * 3 / 2.5 from above.
    umbra = (np.abs(p[..., 0]) < 0.14) & (np.abs(p[..., 2]) < 0.14) & \
            ~((np.abs(p[..., 0]) < 0.13) & (np.abs(p[..., 2]) < 0.13))
    far = (np.abs(p[..., 0]) > 0.2) | (np.abs(p[..., 2]) > 0.2)
    lit = render(scene, threads=1)
    assert umbra.sum() > 0
    assert np.all(shadowed[umbra] == 0.0)
    np.testing.assert_array_equal(shadowed[far], lit[far])


def test_spot_cone_edge():
    h, inner, outer = 1.0, 20.0, 30.0
    scene = floor_scene([{"type": "spot", "position": [0, h, 0], "direction": [0, -1, 0],
                          "inner_angle": inner, "outer_angle": outer, "intensity": 2.0}],
                        cam_height=3.0)
    image = render(scene, threads=1)[..., 0]
    p = floor_points(scene)
    r = np.hypot(p[..., 0], p[..., 2])
    d = np.hypot(r, h)
    theta = np.degrees(np.arctan2(r, h))
    point = 0.5 * 2.0 * h / d ** 3
    cos_o, cos_i = math.cos(math.radians(outer)), math.cos(math.radians(inner))
    x = np.clip((h / d - cos_o) / (cos_i - cos_o), 0, 1)
    expected = point * x * x * (3 - 2 * x)
    # atol: near the outer edge smoothstep ~ 3x^2 magnifies the float32 hit position's
    # round-off (Embree's u, v); 5e-6 is 5e-6 of the peak (1.0 under the spot).
    np.testing.assert_allclose(image, expected, rtol=2e-5, atol=5e-6)
    # the edge itself: dark beyond the outer cone, full strength inside the inner one
    assert np.all(image[theta > outer + 0.01] == 0.0)
    inside = theta < inner - 0.01
    np.testing.assert_allclose(image[inside], point[inside], rtol=2e-5)
    ring = (theta > inner + 1) & (theta < outer - 1)
    assert ring.sum() > 20 and np.all(image[ring] < point[ring]) and np.all(image[ring] > 0)


# --- raytrace info ------------------------------------------------------------------------------

def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "raytrace", *args], capture_output=True, text=True,
                          cwd=ROOT, timeout=120)


def test_info_describes_the_scene_without_rendering(tmp_path):
    import json

    from raytrace.render import RenderStats, prepare
    from raytrace.scene import load_scene

    out = run_cli("info", str(SCENES / "point_spot.yaml"), "--json", "--width", "40", "--height", "30")
    assert out.returncode == 0, out.stderr
    info = json.loads(out.stdout)
    assert [o["triangles"] for o in info["objects"]] == [2, 20 * 4 ** 5, 12]
    assert info["triangles"] == 2 + 20480 + 12
    sphere = info["objects"][1]
    np.testing.assert_allclose(sphere["bounds"], [[0.0, 0.0, -0.6], [1.2, 1.2, 0.6]], atol=1e-9)
    assert sphere["normals"] == "smooth" and sphere["materials"] == ["red"]
    np.testing.assert_allclose(info["bounds"], [[-6, 0, -6], [6, 1.2, 6]], atol=1e-9)
    assert [l["type"] for l in info["lights"]] == ["point", "spot"]
    assert info["lights"][1]["outer_angle"] == 28.0
    assert {m["name"] for m in info["materials"]} == {"floor", "red", "white"}
    # the plan's ray counts are the ones a render of the same scene casts
    scene = load_scene(SCENES / "point_spot.yaml").with_image(width=40, height=30)
    stats = RenderStats()
    render(scene, threads=1, prepared=prepare(scene), stats=stats)
    assert info["plan"]["primary_rays"] == stats.rays["primary"] == 40 * 30 * 4
    assert 0 < stats.rays["shadow"] <= info["plan"]["shadow_rays_at_most"] == 2 * 40 * 30 * 4
    text = run_cli("info", str(SCENES / "point_spot.yaml"))
    assert "triangles: 20,494" in text.stdout and "cone 20 to 28 degrees" in text.stdout
    bad = run_cli("info", str(tmp_path / "missing.yaml"))
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and "missing.yaml" in bad.stderr
