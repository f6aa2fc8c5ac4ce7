"""Adaptive supersampling (raytrace/sampling.py): deterministic, its samples at the edges, and
the error of uniform sampling at a fraction of the rays."""

import subprocess
import sys

import numpy as np
import pytest

from raytrace import config
from raytrace.analytic import discontinuous_pixels, truth_render
from raytrace.camera import CameraFrame
from raytrace.errors import SceneError
from raytrace.render import RenderOptions, RenderStats, prepare, render
from raytrace.sampling import grown, render_adaptive, second_difference
from raytrace.scene import scene_from_dict

from test_truth import showcase_like

W, H, N = 96, 72, 16


@pytest.fixture(scope="module")
def case():
    scene = showcase_like(W, H, samples=N, subdivisions=6)
    prepared = prepare(scene)
    frame = CameraFrame.from_camera(scene.camera, W, H)
    stats = RenderStats()
    image, counts = render_adaptive(prepared, frame, N, RenderOptions(threads=2), stats)
    # 64 samples away from edges are plenty here: the 16-sample errors measured are edge errors
    truth = truth_render(scene, samples=64)
    return scene, prepared, frame, image, counts, stats, truth


def test_deterministic_for_any_thread_count_and_tile_size(case):
    scene, prepared, _, image, _, _, _ = case
    adaptive = scene.with_image(adaptive=True)
    one = render(adaptive, options=RenderOptions(threads=1), prepared=prepared)
    two = render(adaptive, options=RenderOptions(threads=2, tile_rays=1000), prepared=prepared)
    again = render(adaptive, options=RenderOptions(threads=2), prepared=prepared)
    assert np.array_equal(one, image)
    assert np.array_equal(two, image)
    assert np.array_equal(again, image)


def test_samples_go_to_the_edges(case):
    scene, _, _, _, counts, stats, truth = case
    assert set(np.unique(counts)) == {1, N}
    assert stats.rays["primary"] == W * H + (counts == N).sum() * N
    edges = discontinuous_pixels(scene)
    # The pixels the truth finds a silhouette or shadow edge in are nearly all refined ...
    assert (counts[edges] == N).mean() >= 0.95               # measured 1.0
    # ... and the smooth pixels (two or more pixels from any edge, where the truth is near
    # linear) nearly all keep their one sample.
    near = np.zeros_like(edges)
    for dy in range(-2, 3):
        for dx in range(-2, 3):
            near |= np.roll(np.roll(edges, dy, axis=0), dx, axis=1)
    smooth = ~near & (second_difference(truth) < config.ADAPTIVE_CONTRAST / 2)
    assert smooth.mean() >= 0.5
    assert (counts[smooth] == 1).mean() >= 0.97
    assert (counts == N).mean() <= 0.25                     # measured 0.20 at 96x72


def test_uniform_error_at_a_fraction_of_the_rays(case):
    scene, prepared, _, image, counts, stats, truth = case
    uniform_stats = RenderStats()
    uniform = render(scene, options=RenderOptions(threads=2), prepared=prepared, stats=uniform_stats)
    rmse = lambda im: np.sqrt(((im - truth) ** 2).mean())
    assert rmse(image) <= 1.05 * rmse(uniform)          # measured: equal to 4 digits
    assert rmse(image) <= 0.5 * rmse(render(scene.with_image(samples=1), prepared=prepared))
    # measured 0.26 at this small size, where edges are a large share of the pixels (0.15 at 200x150)
    assert stats.rays["primary"] <= 0.3 * uniform_stats.rays["primary"]


def test_second_difference_ignores_gradients_and_finds_steps():
    ramp = np.linspace(0.0, 1.0, 8) ** 2.2                   # linear in display units
    image = np.repeat(np.repeat(ramp[None, :, None], 5, axis=0), 3, axis=2).astype(np.float64)
    assert second_difference(image)[:, 1:-1].max() == pytest.approx(0.0, abs=1e-6)   # float32
    step = np.zeros((5, 8, 3))
    step[:, 4:] = 0.25
    d = second_difference(step)
    height = 0.25 ** (1 / 2.2)
    assert d[:, 3:5] == pytest.approx(height)                # both sides of the edge
    assert d[:, :3].max() == 0.0 and d[:, 5:].max() == 0.0


def test_grown_adds_the_neighbourhood_clipped_at_the_border():
    mask = np.zeros((6, 7), bool)
    mask[2, 3] = mask[0, 0] = True
    one = grown(mask, 1)
    assert one[1:4, 2:5].all() and one[:2, :2].all()
    assert one.sum() == 9 + 4
    assert grown(mask, 2).sum() == 25 + 9 - 6      # the 5x5 and the clipped 3x3 overlap in 3x2
    assert np.array_equal(grown(mask, 0), mask)


def test_scene_key_and_cli_flag(tmp_path):
    data = {"camera": {"position": [0, 0, 3], "look_at": [0, 0, 0]},
            "image": {"width": 8, "height": 6, "adaptive": True},
            "objects": [{"shape": "sphere"}]}
    assert scene_from_dict(data).image.adaptive is True
    data["image"]["adaptive"] = "yes"
    with pytest.raises(SceneError) as err:
        scene_from_dict(data, file="s.yaml")
    assert "image.adaptive" in str(err.value) and "s.yaml" in str(err.value)
    # --adaptive on the command line gives the same image as adaptive: true in the file
    import yaml
    from raytrace.image_io import read_image
    from raytrace.scene import load_scene
    data["image"] = {"width": 24, "height": 18, "samples": 4}
    data["lights"] = [{"direction": [-1, -1, -1]}]
    (tmp_path / "s.yaml").write_text(yaml.safe_dump(data))
    subprocess.run([sys.executable, "-m", "raytrace", "render", str(tmp_path / "s.yaml"),
                    "-o", str(tmp_path / "s.exr"), "--float", "--adaptive"], check=True)
    flag = read_image(tmp_path / "s.exr")
    scene = load_scene(tmp_path / "s.yaml")
    assert np.array_equal(flag, render(scene.with_image(adaptive=True)))
    assert flag.max() > 0.3
    assert not np.array_equal(flag, render(scene))     # it really took the adaptive path
