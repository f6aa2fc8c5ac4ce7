"""The render plan: every stage a scene does not need is skipped, as the work counters show,
and the rays cast match what the geometry says they must be."""

from __future__ import annotations

import numpy as np
import pytest

from raytrace.camera import CameraFrame, sample_offsets
from raytrace.framing import scene_from_dict
from raytrace.pipeline.options import RenderOptions, RenderStats
from raytrace.pipeline.prepare import prepare
from raytrace.pipeline.render import render

W, H = 48, 36
HALF = 1.5     # half-size of the floor square: the camera sees its edges, so some rays miss


def floor_scene(lights, floor=None, extra=(), samples=1, ambient=0.1):
    """A camera above a square floor (y = 0, size 2 HALF), looking obliquely down at it."""
    return scene_from_dict({
        "camera": {"position": [0.3, 2.0, 2.5], "look_at": [0, 0, 0], "fov": 60},
        "image": {"width": W, "height": H, "samples": samples},
        "ambient": ambient,
        "lights": lights,
        "materials": {"floor": floor or {"diffuse": 0.5},
                      "ball": {"diffuse": 0.7, "specular": 0.4}},
        "objects": [{"shape": "plane", "center": [0, 0, 0], "normal": [0, 1, 0], "size": 2 * HALF,
                     "material": "floor"}, *extra],
    })


def floor_rays_that_hit(scene) -> int:
    """Camera rays (all samples) that meet the floor square, from the ray-plane closed form."""
    w, h, n = scene.image.width, scene.image.height, scene.image.samples
    frame = CameraFrame.from_camera(scene.camera, w, h)
    pixels = np.arange(w * h)
    d = frame.directions(np.repeat(pixels, n), sample_offsets(pixels, n).reshape(-1, 2))
    t = -frame.origin[1] / d[:, 1]
    p = frame.origin + t[:, None] * d
    inside = (t > 0) & (np.abs(p[:, 0]) < HALF) & (np.abs(p[:, 2]) < HALF)
    # no ray may graze an edge, or the count would depend on round-off
    assert np.abs(np.abs(p[inside][:, [0, 2]]) - HALF).min() > 1e-4
    return int(inside.sum())


def run(scene, **options):
    stats = RenderStats()
    image = render(scene, options=RenderOptions(**options), stats=stats)
    return image, stats


SUN = {"type": "directional", "direction": [0.3, -1.0, 0.2], "shadows": True}
UNDER = {"type": "directional", "direction": [0.0, 1.0, 0.0], "shadows": True}   # from below


def test_rays_cast_match_the_closed_form_count():
    scene = floor_scene([SUN], samples=4)
    hits = floor_rays_that_hit(scene)
    assert 0.3 * W * H * 4 < hits < W * H * 4          # some rays miss, most hit
    _, stats = run(scene)
    assert stats.rays["primary"] == W * H * 4
    assert stats.work["hits"] == hits
    # every floor point faces the sun: one shadow ray each, none from misses
    assert stats.rays["shadow"] == hits


def test_no_shadow_rays_for_lights_without_shadows_or_facing_away():
    hits = floor_rays_that_hit(floor_scene([SUN]))
    _, off = run(floor_scene([{**SUN, "shadows": False}]))
    assert off.rays["shadow"] == 0
    assert off.work["light_evaluations"] == hits
    _, away = run(floor_scene([UNDER]))          # the floor faces away from this light
    assert away.rays["shadow"] == 0
    _, both = run(floor_scene([SUN, {**SUN, "direction": [-0.2, -1, 0], "shadows": False}, UNDER]))
    assert both.rays["shadow"] == hits           # only the first light casts
    assert both.work["light_evaluations"] == 3 * hits


def test_skipping_shadows_changes_nothing_where_nothing_occludes():
    on, _ = run(floor_scene([SUN]))
    off, _ = run(floor_scene([{**SUN, "shadows": False}]))
    np.testing.assert_array_equal(on, off)


def test_highlights_only_where_a_specular_material_is_lit():
    ball = {"shape": "sphere", "center": [0, 0.5, 0], "radius": 0.5, "subdivisions": 3,
            "material": "ball"}
    _, plain = run(floor_scene([SUN, UNDER]))
    assert plain.work["highlights"] == 0
    scene = floor_scene([SUN, UNDER], extra=[ball])
    image, stats = run(scene)
    # a highlight is evaluated for each light at every ball hit the light reaches (it faces the
    # light and its shadow ray is free: the shadow AOV), and nowhere else
    aov = render(scene.with_image(aovs=("object_id", "shadow")))
    on_ball = aov[..., 3] == 1
    reached = sum(int((on_ball & (aov[..., 4 + k] == 1)).sum()) for k in range(2))
    assert 0 < reached < 2 * on_ball.sum()        # UNDER reaches no ball hit seen from above
    assert stats.work["highlights"] == reached
    assert 0 < stats.work["interpolated_normals"] == on_ball.sum() < stats.work["hits"]
    assert np.isfinite(image).all()


def test_flat_objects_never_interpolate_normals():
    _, stats = run(floor_scene([SUN]))
    assert stats.work["interpolated_normals"] == 0
    assert not prepare(floor_scene([SUN])).plan.smooth


def test_ambient_only_has_no_light_work_and_is_c_r_times_c_a():
    scene = floor_scene([], ambient=0.25)
    image, stats = run(scene)
    assert stats.rays["shadow"] == 0
    assert stats.work["light_evaluations"] == stats.work["highlights"] == 0
    assert not prepare(scene).plan.lit
    lit = image[..., 0] != scene.image.background[0]
    assert lit.sum() == stats.work["hits"]
    np.testing.assert_allclose(image[lit], 0.5 * 0.25, rtol=1e-6)


@pytest.mark.parametrize("threads,tile_rays", [(1, 97), (2, 1000), (2, 1 << 20)])
def test_same_image_and_counts_for_any_tiling_and_thread_count(threads, tile_rays):
    ball = {"shape": "sphere", "center": [0, 0.5, 0], "radius": 0.5, "subdivisions": 3,
            "material": "ball"}
    scene = floor_scene([SUN, {**UNDER, "direction": [0.5, -0.5, 0.5]}], extra=[ball], samples=2)
    ref, ref_stats = run(scene, threads=1)
    image, stats = run(scene, threads=threads, tile_rays=tile_rays)
    np.testing.assert_array_equal(image, ref)
    assert stats.rays == ref_stats.rays and stats.work == ref_stats.work


@pytest.mark.parametrize("p", [0, 1, 2, 7, 32, 64.0, 1000, 12.5, np.float32(40)])
def test_power_is_x_to_the_p_to_float32_round_off(p):
    from raytrace.shading import power

    x = np.concatenate([[0.0, 1.0], np.linspace(0, 1, 1001)[1:-1] ** 0.5]).astype(np.float32)
    exact = np.power(x.astype(np.float64), float(p))
    got = power(x, p)
    assert got.dtype == np.float32
    np.testing.assert_allclose(got, exact, rtol=2 ** -23, atol=1e-38)
    per_hit = power(x, np.full(len(x), p, np.float32))       # one exponent per hit: np.power
    np.testing.assert_allclose(per_hit, exact, rtol=4 * 2 ** -23, atol=1e-38)
