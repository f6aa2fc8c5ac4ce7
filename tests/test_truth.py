"""The yardstick itself: analytic.truth_render converges to the box-filtered pixel integral and
agrees with the mesh renderer on a fine icosphere (the benchmark measures against it)."""

import numpy as np

from raytrace import config
from raytrace.analytic import analytic_render, edge_mask, truth_render
from raytrace.framing import scene_from_dict
from raytrace.pipeline.render import render
from raytrace.testing import scenes


def showcase_like(width=64, height=48, samples=16, subdivisions=6):
    """A sphere on a ground plane, a key light with shadows, a fill light, a Blinn-Phong
    highlight: every discontinuity of the showcase."""
    return scene_from_dict(scenes.showcase_like(width, height, samples, subdivisions))


def test_box_filter_of_a_straight_edge_is_the_covered_fraction():
    # A lit square seen face-on (its plane perpendicular to the view axis, so raster space maps
    # linearly onto it), its right edge at raster x = 20.3: column 20 is 30% covered.
    # 32 columns x 32 rows of strata: one stratum per row straddles the edge, so the estimate's
    # standard deviation is sqrt(32 * 0.25) / 1024 = 0.003; 0.012 is four of them.
    width, height, fov = 40, 30, 40.0
    half_w = np.tan(np.radians(fov) / 2) * width / height      # image plane half-width at z = 1
    edge_x = 20.3
    x_world = (2 * edge_x / width - 1) * half_w * 5.0           # at distance 5
    size = 20.0
    scene = scene_from_dict({
        "camera": {"position": [0, 0, 5], "look_at": [0, 0, 0], "fov": fov},
        "image": {"width": width, "height": height},
        "lights": [{"direction": [0, 0, -1], "color": 1.0, "shadows": False}],
        "materials": {"m": {"diffuse": 0.5}},
        "objects": [{"shape": "plane", "center": [x_world - size / 2, 0, 0], "normal": [0, 0, 1],
                     "size": size, "material": "m"}],
    })
    truth = truth_render(scene)
    assert np.allclose(truth[:, :20], 0.5, atol=1e-12)          # fully covered: exact
    assert np.allclose(truth[:, 21:], 0.0, atol=1e-12)          # not covered
    assert np.abs(truth[:, 20] - 0.5 * 0.3).max() <= 0.012
    assert abs(truth[:, 20].mean() - 0.15) <= 0.003              # 90 pixels: sigma / sqrt(90)


def test_truth_is_converged():
    # The default truth against one with 4x the samples everywhere and 2x at edges, another seed.
    scene = showcase_like(48, 36)
    truth = truth_render(scene)
    finer = truth_render(scene, samples=1024, edge_samples=2048, seed=12345)
    diff = np.abs(truth - finer)
    edges = edge_mask(scene)
    assert diff[~edges].max() <= 1.5e-3
    assert np.sqrt((diff ** 2).mean()) <= 5e-4
    # and it is far closer than what it measures: the renderer's own 16-sample sampling error
    sixteen = analytic_render(scene, samples=16)
    assert np.sqrt(((sixteen - finer) ** 2).mean()) >= 10 * np.sqrt((diff ** 2).mean())


def test_truth_agrees_with_the_renderer_on_a_fine_icosphere():
    scene = showcase_like(64, 48, samples=256, subdivisions=6)
    image = render(scene).astype(np.float64)
    # Same sample positions: only tessellation and float32 round-off remain.
    same = analytic_render(scene, seed=config.SAMPLE_SEED)
    diff = np.abs(image - same).max(axis=2)
    assert np.percentile(diff, 99) <= 1e-3
    assert (diff > 0.02).mean() <= 0.005
    # Against the converged truth (other sample positions): away from edges within 0.4% of the
    # value (measured 0.17%: the renderer's 256-sample error on the highlight), and an RMSE
    # that is the 256-sample edge error (measured 7.8e-4).
    truth = truth_render(scene)
    away = ~edge_mask(scene)
    rel = np.abs(image - truth) / np.maximum(truth, 0.02)
    assert rel[away].max() <= 4e-3
    assert np.sqrt(((image - truth) ** 2).mean()) <= 1.5e-3
