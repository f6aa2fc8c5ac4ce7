"""Adaptive supersampling (raytrace/sampling.py): deterministic, its samples at the edges and
graded by the edges' contrast, and the error of uniform sampling at a fraction of the rays."""

import subprocess
import sys

import numpy as np
import pytest

from raytrace import config
from raytrace.analytic import discontinuous_pixels, truth_render
from raytrace.camera import CameraFrame
from raytrace.errors import SceneError
from raytrace.framing import scene_from_dict
from raytrace.pipeline.adaptive import (
    centre_correction,
    centre_correction_reference,
    grown,
    render_adaptive,
    sample_counts,
    second_difference,
    second_difference_reference,
)
from raytrace.pipeline.options import RenderOptions, RenderStats
from raytrace.pipeline.prepare import prepare
from raytrace.pipeline.render import render
from raytrace.testing.scenes import showcase_like

W, H, N = 96, 72, 16


@pytest.fixture(scope="module")
def case():
    scene = scene_from_dict(showcase_like(W, H, samples=N, subdivisions=6))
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
    three = render(adaptive, options=RenderOptions(threads=3, tile_rays=777), prepared=prepared)
    again = render(adaptive, options=RenderOptions(threads=2), prepared=prepared)
    for other in (one, two, three, again):
        assert np.array_equal(other, image)


def edge_steps(truth):
    """(H, W) the largest display-encoded difference in each pixel's 3x3 neighbourhood of the
    truth: the height of the step an edge pixel sits on."""
    v = np.clip(truth, 0.0, 1.0) ** (1 / 2.2)
    h, w = v.shape[:2]
    pad = np.pad(v, ((1, 1), (1, 1), (0, 0)), mode="edge")
    nb = np.stack([pad[dy:dy + h, dx:dx + w] for dy in range(3) for dx in range(3)])
    return (nb.max(axis=0) - nb.min(axis=0)).max(axis=-1)


def test_samples_go_to_the_edges_graded_by_contrast(case):
    scene, _, _, _, counts, stats, truth = case
    squares = {k * k for k in range(1, 9)}                  # k x k strata, k <= 2 sqrt(16)
    assert set(np.unique(counts).tolist()) <= squares
    assert stats.rays["primary"] == W * H + counts[counts > 1].sum()
    edges = discontinuous_pixels(scene)
    # Every pixel the truth finds a silhouette or shadow edge in is refined ...
    assert (counts[edges] > 1).mean() >= 0.95                # measured 1.0
    # ... most refinement rays are spent at the edges, and the refined pixels away from them are
    # where the truth bends (the highlight rim) ...
    refined = counts > 1
    near_edge = grown(edges, 1)
    assert counts[refined & near_edge].sum() >= 0.8 * counts[refined].sum()    # measured 0.95
    bends = second_difference(truth) > config.ADAPTIVE_CONTRAST / 2
    # measured 0
    assert (refined & ~near_edge & ~bends).sum() <= 0.05 * (refined & ~near_edge).sum()
    # ... the smooth pixels (two or more pixels from any edge, where the truth is near linear)
    # keep their one sample ...
    smooth = ~grown(edges, 2) & (second_difference(truth) < config.ADAPTIVE_CONTRAST / 2)
    assert smooth.mean() >= 0.5
    assert (counts[smooth] == 1).mean() >= 0.97              # measured 1.0
    assert refined.mean() <= 0.15                             # measured 0.09 at 96x72
    # ... and strong edges get more samples than weak ones (mean counts measured: 24.8 on
    # steps over 128/255, 9.3 on steps of 32-64/255; uniform refinement would give 16 to both).
    step = edge_steps(truth)
    strong, weak = edges & (step > 128 / 255), edges & (step > 32 / 255) & (step < 64 / 255)
    assert strong.sum() >= 50 and weak.sum() >= 20
    assert counts[strong].mean() >= 1.25 * N
    assert counts[weak].mean() <= 0.75 * N


def test_uniform_error_at_a_fraction_of_the_rays(case):
    scene, prepared, _, image, counts, stats, truth = case
    uniform_stats = RenderStats()
    uniform = render(scene, options=RenderOptions(threads=2), prepared=prepared,
                     stats=uniform_stats)
    def rmse(im):
        return np.sqrt(((im - truth) ** 2).mean())

    assert rmse(image) <= rmse(uniform)                  # measured 0.84x
    # 0.16x
    assert rmse(image) <= 0.25 * rmse(render(scene.with_image(samples=1), prepared=prepared))
    # measured 0.16 at this small size, where edges are a large share of the pixels
    assert stats.rays["primary"] <= 0.2 * uniform_stats.rays["primary"]


def test_sample_counts_follow_the_contrast_rule():
    t, full = config.ADAPTIVE_CONTRAST, config.ADAPTIVE_FULL_CONTRAST
    d = np.array([[0.0, t, t * 1.01, full, 1.0, 4.0]])

    def k(n, x):
        lo = max(1, min(config.ADAPTIVE_MIN_SIDE, int(np.sqrt(n) + 1e-9)))
        hi = int(2 * np.sqrt(n) + 1e-9)
        return int(np.clip(np.rint(np.sqrt(n) * (x / full) ** config.ADAPTIVE_EXPONENT), lo, hi))

    for n in (2, 4, 9, 16, 64):
        got = sample_counts(d, n)
        assert got.dtype == np.int32
        assert got[0].tolist() == [1, 1] + [k(n, x) ** 2 for x in d[0, 2:]]
        assert got[0, 3] == round(np.sqrt(n)) ** 2           # contrast ``full``: about n samples
        assert got.max() <= 4 * n                             # never more than 4x
    # 16 spp: at least 3x3 once refined (2x2 jittered samples are worse than the centre on
    # weak gradients), 6x6 on a black-to-white step, at most 8x8
    assert sample_counts(d, 16)[0].tolist() == [1, 1, 9, 16, 36, 64]
    assert sample_counts(d, 2)[0].tolist() == [1, 1, 1, 1, 4, 4]   # 2 spp: 2x2 on strong edges only
    assert sample_counts(d, 1).tolist() == [[1] * 6]
    # monotone in the contrast, and a grown ring gets the smallest refined count
    ramp = np.linspace(0.0, 1.0, 200)[None, :]
    assert (np.diff(sample_counts(ramp, 16)[0]) >= 0).all()
    spot = np.zeros((5, 5))
    spot[2, 2] = 1.0
    ring = sample_counts(spot, 16, grow=1)
    assert ring[2, 2] == 36 and ring.sum() == 36 + 8 * 9 + 16


def test_refining_order_is_the_stable_sort_by_count():
    from raytrace.pipeline.contrast_kernel import refining_order

    rng = np.random.default_rng(5)
    counts = rng.choice(np.array([1, 1, 1, 4, 9, 16, 64], np.int32), 37 * 23)
    order = rng.permutation(counts.size).astype(np.int64)
    pixels, starts = refining_order(counts, order)
    refined = order[counts[order] > 1]
    want = refined[np.argsort(counts[refined], kind="stable")]   # ties keep ``order``'s order
    assert np.array_equal(pixels, want)
    assert starts.tolist()[-1] == len(want) and starts[:2].tolist() == [0, 0]
    for n in range(len(starts) - 1):
        assert (counts[pixels[starts[n]:starts[n + 1]]] == n).all()
    # a frame with nothing refined: no pixels, every run empty
    pixels, starts = refining_order(np.ones(10, np.int32), np.arange(10, dtype=np.int64))
    assert pixels.size == 0 and not starts.any()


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


def test_second_difference_kernel_matches_the_numpy_reference():
    rng = np.random.default_rng(7)
    image = rng.normal(0.5, 0.6, (37, 23, 3)).astype(np.float32)
    image[3, 4, 1], image[5, 6, 0], image[7, 8, 2], image[0, 0, 0] = np.nan, np.inf, -np.inf, 1e30
    for im in (image, image[:1], image[:, :1], image[:1, :1], image.astype(np.float64)):
        got = second_difference(im)
        assert got.dtype == np.float32 and np.isfinite(got).all()
        # The same float32 steps, but x**(1/2.2) may round differently (NumPy's SIMD power
        # against the kernel's scalar powf: 1-2 ulp seen on AVX-512 Intel): each of the four
        # terms of |a + b - 2c| (all in [0, 1]) may then be 2 ulp of 1 off, 8 eps in all.
        np.testing.assert_allclose(got, second_difference_reference(im), rtol=0,
                                   atol=8 * np.finfo(np.float32).eps)


def test_second_difference_is_the_same_in_bands_of_rows():
    image = np.random.default_rng(8).random((131, 17, 3)).astype(np.float32)
    one = second_difference(image)
    for workers in (2, 3):     # 4 and 6 bands, rows 32-33 each: each band's border rows count
        assert np.array_equal(second_difference(image, workers).view(np.uint32),
                              one.view(np.uint32))
    # a step in a band's first row (65) reaches the last row of the band above it
    step = np.zeros_like(image)
    step[65, 8] = 1.0
    assert second_difference(step, 2)[64, 8] == second_difference(step, 2)[66, 8] == 1.0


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

    from raytrace.framing import load_scene
    from raytrace.io.images import read_image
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


def test_each_pixel_is_a_uniform_render_at_its_count(case):
    scene, prepared, _, image, counts, _, _ = case
    for n in np.unique(counts).tolist():
        at = counts == n
        uniform = render(scene.with_image(samples=n), prepared=prepared)
        if n == 1:      # kept at the centre sample: corrected from the neighbours' centres
            uniform = centre_correction_reference(uniform, counts)
        assert np.array_equal(image[at], uniform[at]), n
    plain, plain_counts = render_adaptive(prepared, CameraFrame.from_camera(scene.camera, W, H),
                                          N, RenderOptions(threads=2), RenderStats(),
                                          correct=False)
    assert np.array_equal(plain_counts, counts)
    assert np.array_equal(plain[counts > 1], image[counts > 1])
    centre = render(scene.with_image(samples=1), prepared=prepared)
    assert np.array_equal(plain[counts == 1], centre[counts == 1])


def test_centre_correction_is_the_box_average_of_a_quadratic():
    # f = a x^2 + b y^2 + c xy + linear: the mean over the unit square around a pixel's centre
    # is f(centre) + (a + b) / 12 (= (f_xx + f_yy) / 24), and the 4 neighbours' centres give
    # f_xx + f_yy exactly, away from the border
    y, x = np.mgrid[0:9, 0:11].astype(np.float64)
    f = 0.002 * x * x + 0.003 * y * y + 0.001 * x * y + 0.01 * x + 0.2
    image = np.repeat(f[..., None], 3, axis=2).astype(np.float32)
    counts = np.ones((9, 11), np.int32)
    counts[4, 5] = 16                                # refined: left as it is
    got = centre_correction(image, counts)
    want = f + (0.002 + 0.003) / 12
    inner = np.zeros_like(counts, bool)
    inner[1:-1, 1:-1] = True
    inner[4, 5] = False
    assert np.abs(got[inner] - want[inner][:, None]).max() <= 4e-7      # float32 rounding
    assert np.array_equal(got[4, 5], image[4, 5])
    # a linear image (and a constant one) is its own box average: unchanged but for rounding
    lin = np.repeat((0.01 * x + 0.02 * y + 0.1)[..., None], 3, axis=2).astype(np.float32)
    assert np.abs(centre_correction(lin, counts) - lin)[1:-1, 1:-1].max() <= 1e-7
    # never below 5/6 of the pixel for colours >= 0: a bright dot among black pixels
    dot = np.zeros((5, 5, 3), np.float32)
    dot[2, 2] = 1.0
    out = centre_correction(dot, np.ones((5, 5), np.int32))
    assert out[2, 2, 0] == pytest.approx(5 / 6) and out[1, 2, 0] == pytest.approx(1 / 24)


def test_centre_correction_kernel_matches_the_numpy_reference():
    rng = np.random.default_rng(9)
    image = rng.random((67, 23, 3)).astype(np.float32)
    counts = rng.choice(np.array([1, 1, 1, 9, 16], np.int32), (67, 23))
    want = centre_correction_reference(image, counts).view(np.uint32)
    for workers in (1, 2, 3):           # bands of rows: each band's border rows count
        assert np.array_equal(centre_correction(image, counts, workers).view(np.uint32), want)
    for im, c in ((image[:1], counts[:1]), (image[:, :1], counts[:, :1]),
                  (image[:1, :1], counts[:1, :1])):
        assert np.array_equal(centre_correction(im, c).view(np.uint32),
                              centre_correction_reference(im, c).view(np.uint32))
    # AOV channels past the colour ride along unchanged
    five = np.concatenate([image, rng.random((67, 23, 2)).astype(np.float32)], axis=2)
    out = centre_correction(five, counts)
    assert np.array_equal(out[..., 3:], five[..., 3:])
    assert np.array_equal(out[..., :3].view(np.uint32), want)


def test_aov_channels_ride_along_without_changing_the_colour(case):
    scene, prepared, _, image, counts, _, _ = case
    with_aovs = scene.with_image(adaptive=True, aovs=("depth", "object_id"))
    from raytrace.pipeline.prepare import Prepared
    prep = Prepared(with_aovs, prepared.geometry, prepared.accel, prepared.materials, prepared.plan,
                    prepared.setup_seconds, prepared.table)
    out = render(with_aovs, options=RenderOptions(threads=2, tile_rays=1500), prepared=prep)
    assert out.shape == (H, W, 5)
    # same counts, same samples: equal to float32 rounding (the AOV film sums in another order,
    # measured 2.4e-7, as in uniform renders)
    assert np.abs(out[..., :3] - image).max() <= 1e-6
    # every pixel's channels are those of a uniform render at its own count (the colour of
    # those kept at one sample corrected from their neighbours' centres)
    for n in (1, 16):
        uniform = render(with_aovs.with_image(adaptive=False, samples=n), prepared=prep)
        if n == 1:
            uniform = centre_correction_reference(uniform, counts)
        at = counts == n
        assert at.sum() > 100
        assert np.array_equal(out[at], uniform[at])
    assert set(np.unique(out[..., 4]).tolist()) <= {-1.0, 0.0, 1.0}


def test_the_compiled_plan_is_the_numpy_rule_in_bands():
    # render_adaptive's plan (contrast, counts, correction and refining order in one compiled
    # pass per band of 4-row blocks) against sample_counts, centre_correction_reference and one
    # refining_order over the frame: the same counts, bits and groups for any thread count
    from raytrace.pipeline.adaptive import _count_groups, _plan
    from raytrace.pipeline.contrast_kernel import refining_order
    from raytrace.pipeline.tiles import block_order

    rng = np.random.default_rng(11)
    for h, w in ((70, 45), (3, 5)):
        image = (rng.random((h, w, 3)) ** 3).astype(np.float32)
        image[h // 2:] = 0.3                         # flat rows too: pixels kept at one sample
        order = block_order(w, h)
        for n in (4, 16, 25):
            counts = sample_counts(second_difference(image), n)
            want = centre_correction_reference(image, counts)
            pixels, starts = refining_order(counts.reshape(-1), order)
            groups = [(pixels[starts[k]:starts[k + 1]], k) for k in range(len(starts) - 1)
                      if starts[k + 1] > starts[k]]
            assert len(groups) >= (2 if n > 4 else 1)
            for workers in (1, 2, 3):
                got, got_counts, runs = _plan(image, order, n, config.ADAPTIVE_CONTRAST,
                                              config.ADAPTIVE_FULL_CONTRAST, True, workers)
                assert np.array_equal(got_counts, counts)
                assert np.array_equal(got.view(np.uint32), want.view(np.uint32))
                got_groups = _count_groups(runs)
                assert [k for _, k in got_groups] == [k for _, k in groups]
                for (a, _), (b, _) in zip(got_groups, groups, strict=True):
                    assert np.array_equal(a, b)
