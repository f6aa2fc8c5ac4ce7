"""Exact spheres (``exact: true``): the closed-form sphere beside Embree's triangles against the
closed form of raytrace.analytic, on both pipelines, and the embreex fallback's icosphere."""

from __future__ import annotations

import dataclasses
import importlib

import numpy as np
import pytest

from raytrace import config, embree4, mesh_cache
from raytrace.analytic import analytic_render
from raytrace.errors import SceneError
from raytrace.framing import scene_from_dict
from raytrace.pipeline.info import scene_info
from raytrace.pipeline.options import RenderOptions, RenderStats
from raytrace.pipeline.prepare import prepare
from raytrace.pipeline.render import render
from raytrace.testing.scenes import sphere_on_plane

fused_module = importlib.import_module("raytrace.pipeline.fused")
pytestmark = pytest.mark.skipif(isinstance(embree4.load(), str), reason="no Embree 4 C API here")

# Centre-sample agreement with the closed form at equal sample positions: the hit point lies on
# the sphere to float32 rounding (|p| <= 3 here: 2.4e-7) and both normals are unit to 6e-8, so
# a colour (at most about 1) moves by a few 1e-7 (measured: 1.0e-6 at most, float64 0.9e-6);
# 1e-5 leaves 10x. Icospheres miss by 3e-2 (subdivisions 3) and 5e-4 (6) in 150-190 pixels, and
# a radius 1e-4 too large in the surface stage by 1e-4 in 145.
TOLERANCE = 1e-5


def lit_scene(width=40, height=30, sphere=None, **over):
    d = sphere_on_plane(width, height, samples=1, ambient=[0.05, 0.05, 0.05],
                        sphere={"exact": True, "material": "shiny", **(sphere or {})},
                        materials={"shiny": {"diffuse": [0.7, 0.4, 0.2], "specular": 0.5,
                                             "exponent": 30},
                                   "phong": {"diffuse": 0.6, "specular": 0.3, "exponent": 8,
                                             "highlight": "phong"}},
                        plane_material="phong",
                        lights=[{"type": "directional", "direction": [-0.5, -1, -0.3]},
                                {"type": "point", "position": [2, 3, 2], "intensity": 8},
                                {"type": "spot", "position": [-2, 3, 1],
                                 "direction": [2, -2.2, -1], "intensity": 6,
                                 "inner_angle": 20, "outer_angle": 35}])
    d.update(over)
    return scene_from_dict(d)


def per_stage(monkeypatch):
    monkeypatch.setattr(fused_module, "fused_reason", lambda prepared, options: "forced")


def off_by(image, truth):
    """(largest error, pixels off by more than TOLERANCE)."""
    err = np.abs(image.astype(np.float64) - truth).max(axis=2)
    return float(err.max()), int((err > TOLERANCE).sum())


def test_exact_sphere_matches_the_closed_form_on_both_pipelines(monkeypatch):
    s = lit_scene()
    truth = analytic_render(s, samples=1)
    prepared = prepare(s)
    assert prepared.geometry.sphere.tolist() == [True, False]
    stats = RenderStats()
    fast = render(s, prepared=prepared, stats=stats)
    assert "one compiled call per tile" in stats.path
    f64 = render(s, prepared=prepared, options=RenderOptions(dtype=np.float64))
    per_stage(monkeypatch)
    slow = render(s, prepared=prepared)
    # the two pipelines do the same arithmetic (surface.sphere_frame, tile_kernel._sphere_lanes)
    assert np.array_equal(fast, slow)
    for image in (fast, f64):
        worst, n_off = off_by(image, truth)
        assert n_off <= 1, (worst, n_off)       # a centre ray may graze the rim within rounding
    # the icosphere the default scene would trace is two orders of magnitude further off
    ico = lit_scene(sphere={"exact": False, "subdivisions": 3})
    assert off_by(render(ico), truth)[1] > 50


def test_a_wrong_radius_in_the_normal_is_caught(monkeypatch):
    # the queries keep the true sphere; the surface stage reads a radius 1% too large: its points
    # leave the sphere and its normals are not unit, and the closed-form test sees it
    s = lit_scene()
    prepared = prepare(s)
    records = prepared.geometry.records.copy()
    records[prepared.geometry.prim_offset[0], 3] *= 1.01
    bad = dataclasses.replace(prepared, geometry=dataclasses.replace(prepared.geometry,
                                                                     records=records))
    truth = analytic_render(s, samples=1)
    assert off_by(render(s, prepared=bad), truth)[1] > 100
    per_stage(monkeypatch)
    assert off_by(render(s, prepared=bad), truth)[1] > 100


def test_nearest_of_overlapping_spheres_and_a_plane_in_front_and_their_shadows(monkeypatch):
    # two exact spheres that intersect, one shadowing the other, and a small square in front of
    # part of them: the closed-form queries pick the nearest of all, on both pipelines
    d = sphere_on_plane(40, 30, samples=1, ambient=[0.05, 0.05, 0.05], sphere={"exact": True},
                        lights=[{"type": "directional", "direction": [-1, -0.6, -0.2]},
                                {"type": "point", "position": [-2, 2.5, 2], "intensity": 6}],
                        extra_objects=[
                            {"shape": "sphere", "center": [0.9, 1.3, -0.3], "radius": 0.6,
                             "exact": True},
                            {"shape": "plane", "center": [-0.6, 0.9, 1.6], "normal": [0, 0, 1],
                             "size": 0.8}])
    s = scene_from_dict(d)
    truth = analytic_render(s, samples=1)
    prepared = prepare(s)
    assert prepared.accel.sphere_geom.tolist() == [0, 2]
    fast = render(s, prepared=prepared)
    assert off_by(fast, truth)[1] <= 1
    per_stage(monkeypatch)
    assert np.array_equal(fast, render(s, prepared=prepared))


def test_a_wrong_radius_in_the_queries_is_caught():
    # the surface stage keeps the true sphere; the ray queries intersect one 1% too large
    s = lit_scene()
    prepared = prepare(s)
    prepared.accel.sphere_data = prepared.accel.sphere_data * np.float32([1, 1, 1, 1.01])
    assert off_by(render(s, prepared=prepared), analytic_render(s, samples=1))[1] > 30


def test_silhouette_covers_the_analytic_disc():
    # an unlit white sphere on black at ambient 1: hit pixels are 1, misses 0; at 1 spp the
    # renderer's and the closed form's samples are the same rays
    d = sphere_on_plane(64, 48, samples=1, ambient=[1, 1, 1], plane=False, lights=[],
                        camera=((0.3, 1.4, 3.2), (0, 1, 0), 45), sphere={"exact": True},
                        materials={})
    d["objects"][0]["material"] = "white"
    d["materials"] = {"white": {"diffuse": 1.0}}
    s = scene_from_dict(d)
    covered = render(s)[..., 0] > 0.5
    disc = analytic_render(s, samples=1)[..., 0] > 0.5
    assert 600 < disc.sum() < 2400
    assert (covered != disc).sum() <= 1
    d["objects"][0] = {"shape": "sphere", "center": [0, 1, 0], "radius": 1.0, "subdivisions": 1,
                       "material": "white"}
    assert (render(scene_from_dict(d))[..., 0] > 0.5).sum() < disc.sum() - 20   # inscribed


def test_lit_hemisphere_has_no_shadow_acne():
    # one sphere far from the world's origin, a directional light with shadows: every point
    # facing the light is lit (the shadow ray's offset clears the sphere), none darker than
    # its closed form
    shift = 1e3
    d = sphere_on_plane(48, 36, samples=1, plane=False, shift=shift, sphere={"exact": True},
                        lights=[{"type": "directional", "direction": [-0.3, -0.4, -1.0]}])
    s = scene_from_dict(d)
    image, truth = render(s)[..., 0], analytic_render(s, samples=1)[..., 0]
    lit = truth > 1e-3
    assert lit.sum() > 200
    assert (image[lit] < 0.999 * truth[lit] - TOLERANCE).sum() == 0


def test_from_inside_every_ray_hits_and_a_light_inside_lights_every_point():
    # the camera and a point light inside one exact sphere: no ray leaks out, and no shadow ray
    # from the inside wall is blocked before the light (the far side is beyond it)
    d = {"camera": {"position": [0.2, 0.1, 0.3], "look_at": [0, 0, -1], "fov": 100},
         "image": {"width": 32, "height": 24, "samples": 1, "background": [1, 0, 0]},
         "lights": [{"type": "point", "position": [-0.1, 0.2, 0.1], "intensity": 0.5}],
         "objects": [{"shape": "sphere", "center": [0, 0, 0], "radius": 1.0, "exact": True}]}
    s = scene_from_dict(d)
    image = render(s)
    assert (image[..., 1] > 0).all()                              # no background anywhere
    assert off_by(image, analytic_render(s, samples=1))[1] == 0
    # and rays from points near the wall, in every direction, all hit the sphere
    prepared = prepare(s)
    rng = np.random.default_rng(3)
    dirs = rng.normal(size=(4096, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    for start in ((0, 0, 0), (0.999, 0, 0), (0, -0.9999, 0), (0.5, 0.5, 0.7)):
        o = np.asarray([start], np.float32) - prepared.accel.origin.astype(np.float32)
        hits = prepared.accel.intersect(o, dirs.astype(np.float32))
        assert (hits.geom == 0).all()


def test_rays_at_the_rim_hit_and_past_it_miss():
    s = scene_from_dict(sphere_on_plane(8, 6, samples=1, plane=False, sphere={"exact": True}))
    prepared = prepare(s)
    eye = np.array([0.0, 1.0, 5.0])
    theta = np.linspace(0, 2 * np.pi, 2048, endpoint=False)
    ring = np.stack([np.cos(theta), 1.0 + np.sin(theta), np.zeros_like(theta)], axis=1)
    # aim at points of the disc facing the eye at radius r(1 -+ 1e-4) of the silhouette's plane
    for scale, want in ((1 - 1e-4, 0), (1 + 1e-4, -1)):
        # the silhouette circle seen from z = 5: radius sqrt(1 - 1/25) in the plane z = 1/5
        c = np.array([0.0, 1.0, 0.2])
        rho = np.sqrt(1 - 1 / 25) * scale
        target = c + rho * (ring - np.array([0, 1, 0]))
        d = (target - eye) / np.linalg.norm(target - eye, axis=1, keepdims=True)
        o = (eye - prepared.accel.origin)[None].astype(np.float32)
        hits = prepared.accel.intersect(o, d.astype(np.float32))
        assert (hits.geom == want).all(), (scale, (hits.geom != want).sum())


def test_embreex_path_traces_an_icosphere_and_says_so(monkeypatch):
    monkeypatch.setenv("RAYTRACE_RAYS", "embreex")
    monkeypatch.setattr(config, "EXACT_SPHERE_FALLBACK_SUBDIVISIONS", 3)
    s = lit_scene(24, 18)
    prepared = prepare(s)
    assert prepared.accel.path == "embreex"
    assert "exact spheres as icospheres of subdivisions 3" in prepared.accel.description
    assert prepared.geometry.sphere is None
    assert scene_info(prepared)["objects"][0]["triangles"] == 20 * 4 ** 3
    stats = RenderStats()
    image = render(s, prepared=prepared, stats=stats)
    assert "icospheres of subdivisions 3" in stats.path
    err = np.abs(image - analytic_render(s, samples=1)).max(axis=2)
    assert np.median(err) < 0.05 and (err > TOLERANCE).sum() > 20   # close, but facetted


def test_info_cache_keys_and_framing(tmp_path, monkeypatch):
    monkeypatch.setenv("RAYTRACE_CACHE_DIR", str(tmp_path))
    s = lit_scene(16, 12, sphere={"center": [1, 2, 3], "radius": 0.5,
                                  "transform": {"scale": -2, "translate": [1, 0, 0]}})
    info = scene_info(prepare(s))
    sphere = info["objects"][0]
    assert sphere["exact"] and sphere["triangles"] == 0 and info["triangles"] == 2
    np.testing.assert_allclose(sphere["bounds"], [[-2, -5, -7], [0, -3, -5]])
    # an exact and a tessellated sphere are different entries; the packed hit keeps the sphere
    ico = dataclasses.replace(s.objects[0], exact=False)
    assert mesh_cache.entry_key(ico) != mesh_cache.entry_key(s.objects[0])
    assert mesh_cache.packed_key(dataclasses.replace(s, objects=(ico, *s.objects[1:]))) != \
        mesh_cache.packed_key(s)
    before = mesh_cache.stats["packed hits"]
    again = prepare(s)
    assert mesh_cache.stats["packed hits"] == before + 1
    assert again.geometry.sphere.tolist() == [True, False]
    assert np.array_equal(render(s, prepared=again), render(s))
    # a camera framed on the sphere alone is framed on its true bounding sphere
    framed = scene_from_dict({"objects": [{"shape": "sphere", "center": [1, 2, 3],
                                           "radius": 0.5, "exact": True}]})
    assert framed.camera.framing.radius == pytest.approx(0.5)
    assert framed.camera.framing.centre == pytest.approx((1, 2, 3))


@pytest.mark.parametrize("sphere, key, message", [
    ({"exact": "yes"}, "objects[0].exact", "expected true or false"),
    ({"exact": True, "subdivisions": 4}, "objects[0].subdivisions", "no triangles"),
    ({"exact": True, "normals": "flat"}, "objects[0].normals", "no triangles"),
    ({"exact": True, "transform": {"scale": [1, 2, 1]}}, "objects[0].transform.scale",
     "one scale"),
    ({"exact": True, "material": "tex"}, "objects[0].material", "no texture coordinates"),
])
def test_loader_rejects_what_an_exact_sphere_cannot_be(tmp_path, sphere, key, message):
    texture = tmp_path / "t.png"
    texture.write_bytes(b"")
    d = sphere_on_plane(8, 6, sphere=sphere,
                        materials={"tex": {"diffuse_texture": str(texture)}})
    with pytest.raises(SceneError) as err:
        scene_from_dict(d, file="s.yaml")
    assert f"s.yaml: {key}: " in str(err.value) and message in str(err.value)


def test_more_exact_spheres_than_the_cap_is_one_line_exit_2_and_no_output(tmp_path, capsys):
    from raytrace.cli.main import main

    def spheres(n):
        return [{"shape": "sphere", "center": [i, 0, 0], "radius": 0.4, "exact": True}
                for i in range(n)]

    cap = config.EXACT_SPHERES_MAX
    # the cap itself loads, icospheres do not count
    loaded = scene_from_dict({"objects": spheres(cap) + [{"shape": "sphere"}]})
    assert len(loaded.objects) == cap + 1
    objects = [{"shape": "plane"}] + spheres(cap + 1)
    scene = tmp_path / "many.yaml"
    scene.write_text(f"objects: {objects}\n".replace("True", "true"))
    out = tmp_path / "out.png"
    assert main(["render", str(scene), "-o", str(out)]) == 2
    err = capsys.readouterr().err
    # the first exact sphere past the cap is objects[cap + 1] (objects[0] is the plane)
    assert err.startswith(f"raytrace: error: {scene}: objects[{cap + 1}].exact: at most {cap} ")
    assert err.count("\n") == 1 and not out.exists()
