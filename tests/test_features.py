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
from raytrace.framing import scene_from_dict
from raytrace.pipeline.render import render
from raytrace.testing.scenes import sphere_on_plane

ROOT = Path(__file__).resolve().parents[1]
SCENES = ROOT / "scenes"


def floor_scene(lights, extra_objects=(), size=64, cam_height=4.0, material=None):
    """A camera straight above a large grey floor (y = 0), looking down."""
    return scene_from_dict({
        "camera": {"position": [0, cam_height, 0], "look_at": [0, 0, 0], "up": [0, 0, -1],
                   "fov": 60},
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

def run_cli(*args, subprocess_run=False):
    """Run ``raytrace ARGS``: in this process by default (the command's own code, without the
    seconds of a fresh interpreter's imports), or as ``python -m raytrace`` with
    ``subprocess_run``. Returns an object with returncode, stdout and stderr."""
    if subprocess_run:
        return subprocess.run([sys.executable, "-m", "raytrace", *args], capture_output=True,
                              text=True, cwd=ROOT, timeout=120)
    import contextlib
    import io
    import types

    from raytrace.cli.main import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main([str(a) for a in args])
    return types.SimpleNamespace(returncode=code, stdout=out.getvalue(), stderr=err.getvalue())


def test_info_describes_the_scene_without_rendering(tmp_path):
    import json

    from raytrace.framing import load_scene
    from raytrace.pipeline.options import RenderStats
    from raytrace.pipeline.prepare import prepare

    out = run_cli("info", str(SCENES / "point_spot.yaml"), "--json", "--width", "40", "--height",
                  "30")
    assert out.returncode == 0, out.stderr
    info = json.loads(out.stdout)
    assert [o["triangles"] for o in info["objects"]] == [2, 20 * 4 ** 5, 12]
    assert info["triangles"] == 2 + 20480 + 12
    sphere = info["objects"][1]
    np.testing.assert_allclose(sphere["bounds"], [[0.0, 0.0, -0.6], [1.2, 1.2, 0.6]], atol=1e-9)
    assert sphere["normals"] == "smooth" and sphere["materials"] == ["red"]
    np.testing.assert_allclose(info["bounds"], [[-6, 0, -6], [6, 1.2, 6]], atol=1e-9)
    assert [light["type"] for light in info["lights"]] == ["point", "spot"]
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
    bad = run_cli("info", str(tmp_path / "missing.yaml"), subprocess_run=True)
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and "missing.yaml" in bad.stderr


# --- materials from mesh files ------------------------------------------------------------------

TWO_QUADS_OBJ = """\
mtllib two.mtl
v -1 -0.5 0
v 0 -0.5 0
v 0 0.5 0
v -1 0.5 0
v 1 -0.5 0
v 1 0.5 0
usemtl red
f 1 2 3
f 1 3 4
usemtl shiny_blue
f 2 5 6
f 2 6 3
"""
TWO_QUADS_MTL = """\
newmtl red
Kd 0.7 0.1 0.05
Ks 0.5 0.5 0.5
illum 1
newmtl shiny_blue
Kd 0.1 0.2 0.9
Ks 0.3 0.25 0.2
Ns 40
illum 2
"""


def quads_scene(tmp_path, ambient, lights=(), material=None, mesh="two.obj"):
    (tmp_path / "two.obj").write_text(TWO_QUADS_OBJ)
    (tmp_path / "two.mtl").write_text(TWO_QUADS_MTL)
    obj = {"mesh": mesh, **({"material": "grey"} if material else {})}
    return scene_from_dict({
        "camera": {"position": [0, 0, 3], "look_at": [0, 0, 0], "fov": 30},
        "image": {"width": 48, "height": 24, "background": [0, 0, 0]},
        "ambient": ambient,
        "lights": list(lights),
        "materials": {"grey": {"diffuse": 0.5}},
        "objects": [obj],
    }, file=str(tmp_path / "s.yaml"), base_dir=tmp_path)


def quad_hits(scene):
    """(hit mask, x of the hit, unit direction toward the eye) per pixel centre on z = 0."""
    w, h = scene.image.width, scene.image.height
    frame = CameraFrame.from_camera(scene.camera, w, h)
    d = frame.directions(np.arange(w * h), np.full((w * h, 2), 0.5))
    t = -frame.origin[2] / d[:, 2]
    p = frame.origin + t[:, None] * d
    inside = (np.abs(p[:, 0]) < 1) & (np.abs(p[:, 1]) < 0.5)
    return inside.reshape(h, w), p[:, 0].reshape(h, w), (-d).reshape(h, w, 3)


def test_mtl_kd_ks_ns_reach_the_image(tmp_path):
    # Ambient only: each group shows its own Kd exactly (c = c_r c_a with c_a = 1).
    scene = quads_scene(tmp_path, ambient=1.0)
    image = render(scene, threads=1)
    inside, x, e = quad_hits(scene)
    left = inside & (x < -0.05)
    right = inside & (x > 0.05)
    assert left.sum() > 100 and right.sum() > 100
    np.testing.assert_allclose(image[left], np.broadcast_to([0.7, 0.1, 0.05], image[left].shape),
                               rtol=1e-6)
    np.testing.assert_allclose(image[right], np.broadcast_to([0.1, 0.2, 0.9], image[right].shape),
                               rtol=1e-6)

    # A light along +z: c = Kd (0.1 + n.l) + Ks (n.h)^Ns on the right; "illum 1" has no highlight.
    lit = quads_scene(tmp_path, ambient=0.1,
                      lights=[{"type": "directional", "direction": [0, 0, -1]}])
    image = render(lit, threads=1)
    l = np.array([0.0, 0.0, 1.0])  # noqa: E741 (light vector)
    hv = e + l
    n_h = hv[..., 2] / np.linalg.norm(hv, axis=-1)
    expected_right = (np.array([0.1, 0.2, 0.9]) * 1.1 + np.array([0.3, 0.25, 0.2])
                      * (n_h[..., None] ** 40))
    np.testing.assert_allclose(image[right], expected_right[right], rtol=2e-5)
    np.testing.assert_allclose(image[left], np.broadcast_to([0.77, 0.11, 0.055], image[left].shape),
                               rtol=1e-6)
    # the highlight is in view
    assert (n_h[right] ** 40).max() > 0.9 and (n_h[right] ** 40).min() < 0.6

    # A material named in the scene wins over the file's.
    named = render(quads_scene(tmp_path, ambient=1.0, material="grey"), threads=1)
    np.testing.assert_allclose(named[inside], 0.5, rtol=1e-6)


def test_glb_base_colour_and_info_groups(tmp_path):
    import json

    import trimesh

    quad = trimesh.Trimesh([[-1, -0.5, 0], [1, -0.5, 0], [1, 0.5, 0], [-1, 0.5, 0]],
                           [[0, 1, 2], [0, 2, 3]], process=False)
    # 51/255 = 0.2 and 204/255 = 0.8: trimesh keeps glTF colours in 8 bits, these survive exactly
    quad.visual = trimesh.visual.TextureVisuals(material=trimesh.visual.material.PBRMaterial(
        name="paint", baseColorFactor=[0.2, 0.8, 0.2, 1.0]))
    quad.export(tmp_path / "quad.glb")
    scene = quads_scene(tmp_path, ambient=1.0, mesh="quad.glb")
    image = render(scene, threads=1)
    inside, _, _ = quad_hits(scene)
    np.testing.assert_allclose(image[inside], np.broadcast_to([0.2, 0.8, 0.2], image[inside].shape),
                               rtol=1e-6)

    (tmp_path / "two.yaml").write_text(
        "camera: {position: [0, 0, 3], look_at: [0, 0, 0]}\nobjects: [{mesh: two.obj}]\n")
    out = run_cli("info", str(tmp_path / "two.yaml"), "--json")
    assert out.returncode == 0, out.stderr
    obj = json.loads(out.stdout)["objects"][0]
    assert dict(zip(obj["materials"], obj["faces_per_material"], strict=True)) == {"two.obj:red": 2,
                                                                      "two.obj:shiny_blue": 2}


# --- Gooch shading -----------------------------------------------------------------------------

def sphere_hits(scene, center, radius):
    """(hit mask, true unit normal, unit direction toward the eye) per pixel centre."""
    w, h = scene.image.width, scene.image.height
    frame = CameraFrame.from_camera(scene.camera, w, h)
    d = frame.directions(np.arange(w * h), np.full((w * h, 2), 0.5))
    oc = frame.origin - np.asarray(center)
    b = d @ oc
    disc = b * b - (oc @ oc - radius ** 2)
    hit = disc > 0
    t = -b - np.sqrt(np.where(hit, disc, 0))
    n = (oc + t[:, None] * d) / radius
    return hit.reshape(h, w), n.reshape(h, w, 3), (-d).reshape(h, w, 3)


def test_gooch_closed_form_on_a_sphere():
    from raytrace.shading import gooch

    mat = {"model": "gooch", "diffuse": [0.6, 0.3, 0.2], "cool": [0.0, 0.1, 0.5],
           "warm": [0.5, 0.4, 0.0],
           "alpha": 0.25, "beta": 0.5, "silhouette": 0.25, "silhouette_color": [0.05, 0.05, 0.05]}
    scene = scene_from_dict({
        "camera": {"position": [0, 0, 4], "look_at": [0, 0, 0], "fov": 35},
        "image": {"width": 80, "height": 80, "background": [1, 1, 1]},
        "ambient": 0.5,                                    # Gooch has no ambient term
        "lights": [{"type": "directional", "direction": [-1, -0.5, -0.6], "intensity": 3.0}],
        "materials": {"g": mat},
        "objects": [{"shape": "sphere", "radius": 1.0, "material": "g", "subdivisions": 6}],
    })
    image = render(scene, threads=1)
    hit, n, e = sphere_hits(scene, (0, 0, 0), 1.0)
    l = np.array([1, 0.5, 0.6]) / np.linalg.norm([1, 0.5, 0.6])  # noqa: E741 (light vector)
    n_dot_l = n @ l
    # the closed form, written out: t k_warm + (1 - t) k_cool, t = (1 + n.l) / 2
    t = (1 + n_dot_l)[..., None] / 2
    c_r = np.array(mat["diffuse"])
    expected = t * (np.array(mat["warm"]) + 0.5 * c_r) + (1 - t) * (np.array(mat["cool"]) + 0.25
                                                                    * c_r)
    n_dot_e = np.einsum("ijk,ijk->ij", n, e)
    body = hit & (n_dot_e > 0.35)                 # clear of the line and the tessellated rim
    line = hit & (n_dot_e < 0.2) & (n_dot_e > 0.05)
    assert body.sum() > 2000 and line.sum() > 50
    # the icosphere's interpolated normals differ from the sphere's by < 1e-3 rad (6 subdivisions)
    np.testing.assert_allclose(image[body], expected[body], atol=2e-3)
    np.testing.assert_allclose(image[line], 0.05, atol=1e-6)
    assert n_dot_l[body].min() < -0.4 and n_dot_l[body].max() > 0.95    # both ends are in view
    np.testing.assert_array_equal(image[~hit], 1.0)       # the icosphere lies inside the sphere
    # the pure function agrees with the formula
    np.testing.assert_allclose(gooch(n_dot_l[body], c_r, mat["cool"], mat["warm"], 0.25, 0.5),
                               expected[body], rtol=1e-12)


def test_gooch_material_errors():
    from raytrace.errors import SceneError

    def load(mat):
        return scene_from_dict({"camera": {"position": [0, 0, 4], "look_at": [0, 0, 0]},
                                "materials": {"g": mat},
                                "objects": [{"shape": "sphere", "material": "g"}]},
                               file="s.yaml")

    with pytest.raises(SceneError,
                       match=r"s.yaml: materials.g.specular: a gooch material has no highlight"):
        load({"model": "gooch", "specular": 0.5})
    with pytest.raises(SceneError, match=r"materials.g.cool: only gooch materials"):
        load({"cool": [0, 0, 1]})
    with pytest.raises(SceneError, match=r"materials.g.silhouette: must be below 1"):
        load({"model": "gooch", "silhouette": 1.5})
    with pytest.raises(SceneError, match=r"materials.g.model: expected one of standard, gooch"):
        load({"model": "toon"})


# --- exposure and display transforms ------------------------------------------------------------

def srgb_encode(x):
    x = np.clip(x, 0, 1)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * x ** (1 / 2.4) - 0.055)


def test_exposure_and_display_transform(tmp_path):
    import OpenImageIO as oiio

    from raytrace.io.images import read_image, write_image

    ramp = np.linspace(0.0, 4.0, 64, dtype=np.float32)
    image = np.repeat(np.stack([ramp, ramp * 0.5, ramp * 0.25], -1)[None], 2, axis=0)
    write_image(tmp_path / "plain.png", image, bit_depth=16)
    write_image(tmp_path / "ev.png", image, bit_depth=16, exposure=-2.0)
    write_image(tmp_path / "ev.exr", image, float32=True, exposure=1.5)
    write_image(tmp_path / "aces.png", image, bit_depth=16, display="aces")

    def png(name):
        return np.asarray(oiio.ImageBuf(str(tmp_path / name)).get_pixels(oiio.FLOAT))

    np.testing.assert_allclose(png("plain.png"), srgb_encode(image), atol=1 / 65535 + 1e-6)
    np.testing.assert_allclose(png("ev.png"), srgb_encode(image / 4), atol=1 / 65535 + 1e-6)
    np.testing.assert_allclose(read_image(tmp_path / "ev.exr"), image * 2 ** 1.5, rtol=1e-7)
    aces = png("aces.png")[0, :, 1]
    # a tone curve: monotone, rolls off instead of clipping (distinct values above linear 1),
    # and darker than plain sRGB at mid grey
    assert np.all(np.diff(aces) >= 0) and len(np.unique(aces[ramp * 0.5 > 1.0])) > 10
    assert aces.max() < 1.0 and png("plain.png")[0, ramp * 0.5 > 1.0, 1].min() == 1.0
    mid = np.argmin(np.abs(ramp * 0.5 - 0.18))
    assert aces[mid] < srgb_encode(ramp[mid] * 0.5)
    bad = run_cli("render", str(SCENES / "point_spot.yaml"), "-o", str(tmp_path / "x.png"),
                  "--exposure", "nan")
    assert bad.returncode == 2 and "--exposure" in bad.stderr and not (tmp_path / "x.png").exists()


# --- AOVs and alpha -----------------------------------------------------------------------------

def aov_data():
    """A shiny sphere on a floor, a directional light with shadows and a point light without."""
    return sphere_on_plane(
        96, 72, background=(0.2, 0.3, 0.4), ambient=[0.1, 0.08, 0.06],
        camera=((0, 2.0, 5.0), (0, 0.5, 0), 40),
        sphere={"material": "shiny"}, plane_material="floor",
        lights=[{"type": "directional", "direction": [-0.5, -1.0, -0.3], "color": [1.0, 0.9, 0.8]},
                {"type": "point", "position": [2.0, 2.5, 2.0], "intensity": 6.0, "shadows": False}],
        materials={"shiny": {"diffuse": [0.7, 0.3, 0.2], "specular": 0.6, "exponent": 30},
                   "floor": {"diffuse": 0.6}})


def aov_scene(**image):
    data = aov_data()
    data["image"].update(image)
    return scene_from_dict(data)


def channels(scene, image):
    from raytrace.pipeline.aov import layout_of

    names = layout_of(scene).names
    assert image.shape[2] == len(names)
    return {name: image[..., i] for i, name in enumerate(names)}


def rgb(ch, layer):
    return np.stack([ch[f"{layer}.{c}"] for c in "RGB"], axis=-1)


def test_aovs_against_the_beauty_and_closed_forms():
    from raytrace.pipeline.prepare import prepare

    scene = aov_scene(aovs=list(("depth", "normal", "albedo", "object_id", "primitive_id", "shadow",
                                 "diffuse", "specular")))
    prepared = prepare(scene)
    image = render(scene, threads=1, prepared=prepared)
    ch = channels(scene, image)
    beauty = image[..., :3]
    obj = ch["id.object"]
    hit = obj >= 0
    # the decomposition: beauty = albedo x (ambient + diffuse) + specular, on every hit
    rebuilt = (rgb(ch, "albedo") * (np.array([0.1, 0.08, 0.06]) + rgb(ch, "diffuse"))
               + rgb(ch, "specular"))
    np.testing.assert_allclose(rebuilt[hit], beauty[hit], rtol=1e-5, atol=1e-6)
    assert rgb(ch, "specular")[hit].max() > 0.3 and (ch["shadow.light0"][hit] == 0).sum() > 50
    # misses: background colour, zero AOVs, ids -1
    np.testing.assert_array_equal(beauty[~hit],
                                  np.broadcast_to(np.float32([0.2, 0.3, 0.4]), beauty[~hit].shape))
    assert np.all(ch["Z"][~hit] == 0) and np.all(ch["id.primitive"][~hit] == -1)
    assert set(np.unique(obj).tolist()) == {-1.0, 0.0, 1.0}

    # depth and ids against geometry: the triangle named by (object, primitive) contains the
    # point at distance Z along the pixel's ray, and Z is the plane's closed-form distance there
    w, h = scene.image.width, scene.image.height
    frame = CameraFrame.from_camera(scene.camera, w, h)
    d = frame.directions(np.arange(w * h), np.full((w * h, 2), 0.5)).reshape(h, w, 3)
    p = frame.origin + ch["Z"][..., None] * d
    geo = prepared.geometry
    face = geo.prim_offset[obj[hit].astype(int)] + ch["id.primitive"][hit].astype(int)
    tri = geo.vertices[geo.faces[face]]
    e0, e1, q = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0], p[hit] - tri[:, 0]
    gram = np.stack([np.stack([(e0 * e0).sum(1), (e0 * e1).sum(1)], -1),
                     np.stack([(e0 * e1).sum(1), (e1 * e1).sum(1)], -1)], -2)
    uv = np.linalg.solve(gram, np.stack([(q * e0).sum(1), (q * e1).sum(1)], -1)[..., None])[..., 0]
    assert np.all(uv > -1e-4) and np.all(uv.sum(1) < 1 + 1e-4)
    off_plane = np.abs(np.einsum("ij,ij->i", q, geo.face_normals[face]))
    assert off_plane.max() < 1e-4
    floor = obj == 1
    t_plane = -frame.origin[1] / d[..., 1]
    np.testing.assert_allclose(ch["Z"][floor], t_plane[floor], rtol=1e-5)
    # normals: the floor's is +y; the sphere's within 2e-3 of the true one (interpolated)
    normal = np.stack([ch["N.X"], ch["N.Y"], ch["N.Z"]], -1)
    np.testing.assert_allclose(normal[floor], np.broadcast_to([0, 1, 0], normal[floor].shape),
                               atol=1e-6)
    ball = obj == 0
    true_n = p[ball] - [0, 1, 0]
    true_n /= np.linalg.norm(true_n, axis=1, keepdims=True)
    assert np.abs(normal[ball] - true_n).max() < 5e-3
    np.testing.assert_allclose(rgb(ch, "albedo")[ball],
                               np.broadcast_to([0.7, 0.3, 0.2], normal[ball].shape))
    # shadow visibility: light 1 casts no shadow ray, so it reaches exactly where n.l > 0;
    # light 0 is blocked on the floor exactly where the sphere stands between
    to_point = np.array([2.0, 2.5, 2.0]) - p
    cos = np.einsum("ijk,ijk->ij", normal, to_point) / np.linalg.norm(to_point, axis=-1)
    # this n·l is from the AOV's rounded normal and depth, the kernel's from its own frame (and
    # NumPy's einsum sums by the CPU's SIMD width): signs within 1e-4 of 0 may differ
    clear = hit & (np.abs(cos) > 1e-4)
    assert clear.sum() > 0.99 * hit.sum()
    np.testing.assert_array_equal(ch["shadow.light1"][clear], (cos[clear] > 0).astype(np.float32))
    l0 = np.array([0.5, 1.0, 0.3]) / np.linalg.norm([0.5, 1.0, 0.3])
    rel = p[floor] - [0, 1, 0]
    b = rel @ l0
    blocked = (b * b - ((rel * rel).sum(1) - 1.0) > 0) & (b < 0)
    rim = np.abs(b * b - ((rel * rel).sum(1) - 1.0)) < 0.05       # tessellated sphere's edge
    np.testing.assert_array_equal(ch["shadow.light0"][floor][~rim],
                                  (~blocked[~rim]).astype(np.float32))
    # no AOV asked: the same colour, three channels
    plain = render(aov_scene(), threads=1)
    assert plain.shape == (h, w, 3)
    np.testing.assert_array_equal(plain, beauty)


def test_alpha_is_coverage_and_colour_is_premultiplied(tmp_path):
    import OpenImageIO as oiio

    from raytrace.io.images import write_image

    scene = aov_scene(samples=4, alpha=True)
    image = render(scene, threads=1)
    assert image.shape[2] == 4
    # premultiplied: the colour is that of a render over black
    black = render(aov_scene(samples=4, background=[0, 0, 0]), threads=1)
    np.testing.assert_allclose(image[..., :3], black, rtol=1e-6, atol=1e-7)
    # coverage: a white, ambient-lit scene over black shows the fraction of samples that hit
    cover = scene_from_dict({**aov_data(), "ambient": 1.0, "lights": [],
                             "materials": {"shiny": {"diffuse": 1.0}, "floor": {"diffuse": 1.0}},
                             "image": {"width": 96, "height": 72, "samples": 4, "background": 0}})
    np.testing.assert_allclose(image[..., 3], render(cover, threads=1)[..., 0], atol=1e-6)
    a = image[..., 3]
    assert set(np.unique(a).tolist()) <= {0.0, 0.25, 0.5, 0.75, 1.0} and (a == 0).sum() > 100 \
        and ((a > 0) & (a < 1)).sum() > 20
    # PNG: 8-bit RGBA with un-premultiplied sRGB colour (OpenImageIO's convention for PNG)
    write_image(tmp_path / "a.png", image)
    png = oiio.ImageBuf(str(tmp_path / "a.png"))
    assert png.spec().channelnames == ("R", "G", "B", "A")
    raw = np.asarray(png.get_pixels(oiio.UINT8)).astype(float) / 255
    np.testing.assert_allclose(raw[..., 3], a, atol=0.5 / 255 + 1e-9)
    full = a == 1
    # within one 8-bit step (OCIO's sRGB curve and rounding)
    np.testing.assert_allclose(raw[full][:, :3], srgb_encode(image[full][:, :3]),
                               atol=1 / 255 + 1e-6)


def test_aov_exr_channels_through_the_cli(tmp_path):
    import OpenImageIO as oiio

    out = tmp_path / "aovs.exr"
    r = run_cli("render", str(SCENES / "aovs.yaml"), "-o", str(out), "--width", "64", "--height",
                "48", "--samples", "1", "--aov", "depth,normal,object_id", "--alpha")
    assert r.returncode == 0, r.stderr
    inp = oiio.ImageInput.open(str(out))
    spec = inp.spec()
    assert spec.channelnames == ("R", "G", "B", "A", "Z", "N.X", "N.Y", "N.Z", "id.object")
    assert ([str(f) for f in spec.channelformats] == ["half"] * 4 + ["float"] + ["half"] * 3
            + ["float"])
    assert spec.alpha_channel == 3 and spec.z_channel == 4
    pixels = inp.read_image(oiio.FLOAT)
    inp.close()
    assert np.isfinite(pixels).all() and pixels[..., 4].max() > 1.0
    # the scene file's own list, and "all"
    info = run_cli("info", str(SCENES / "aovs.yaml"), "--json")
    import json
    assert json.loads(info.stdout)["image"]["aovs"] == ["depth", "normal", "albedo", "shadow",
                                                        "diffuse", "specular"]
    bad = run_cli("render", str(SCENES / "aovs.yaml"), "-o", str(tmp_path / "x.png"), "--aov",
                  "depth")
    assert bad.returncode == 2 and "EXR" in bad.stderr and not (tmp_path / "x.png").exists()
    bad = run_cli("render", str(SCENES / "aovs.yaml"), "-o", str(tmp_path / "x.exr"), "--aov",
                  "depht")
    assert bad.returncode == 2 and "depht" in bad.stderr and bad.stderr.count("\n") == 1


def test_aov_decomposition_with_two_sided_phong_and_spot_light():
    # A two-sided card lit from behind by a spot light, a Phong sphere and a Gooch sphere: the
    # decomposition holds wherever the textbook model shades, and the lighting AOVs are 0 on Gooch.
    scene = scene_from_dict({
        "camera": {"position": [0, 0.5, 5], "look_at": [0, 0.5, 0], "fov": 45},
        "image": {"width": 80, "height": 60, "aovs": "all"},
        "ambient": 0.05,
        "lights": [{"type": "spot", "position": [0, 1, -3], "direction": [0, -0.2, 1],
                    "intensity": 20, "inner_angle": 30, "outer_angle": 50},
                   {"type": "directional", "direction": [0.3, -1, -0.5]}],
        "materials": {"card": {"diffuse": [0.2, 0.7, 0.3], "specular": 0.3, "two_sided": True},
                      "ph": {"diffuse": 0.5, "specular": [0.5, 0.4, 0.3], "exponent": 12,
                             "highlight": "phong"},
                      "g": {"model": "gooch", "diffuse": 0.5}},
        "objects": [{"shape": "plane", "center": [-1.2, 0.5, 0], "normal": [0, 0, 1], "size": 1.6,
                     "material": "card"},
                    {"shape": "sphere", "center": [0.9, 0.5, 0], "radius": 0.6, "material": "ph"},
                    {"shape": "sphere", "center": [0.9, 1.6, -1], "radius": 0.4, "material": "g"}],
    })
    image = render(scene, threads=1)
    ch = channels(scene, image)
    obj = ch["id.object"]
    textbook = (obj == 0) | (obj == 1)
    rebuilt = rgb(ch, "albedo") * (0.05 + rgb(ch, "diffuse")) + rgb(ch, "specular")
    np.testing.assert_allclose(rebuilt[textbook], image[..., :3][textbook], rtol=1e-5, atol=1e-6)
    card = obj == 0
    # the card faces the camera; only its back is lit by the spot: two-sided light reaches it
    assert ch["shadow.light0"][card].mean() > 0.9 and rgb(ch, "diffuse")[card].max() > 0.1
    gooch = obj == 2
    assert gooch.sum() > 20
    for name in ("diffuse.R", "specular.G", "shadow.light0", "shadow.light1"):
        assert np.all(ch[name][gooch] == 0)
