"""raytrace.io.flip (NVIDIA's LDR FLIP in NumPy) against NVIDIA's reference implementation,
the ``flip-evaluator`` package, per pixel and in the mean; the sRGB transfer functions of
raytrace.io.srgb against their float64 formula.

Tolerance: 1e-4 per pixel, 0.1% in the mean. Both sides work in float32 but sum the filters'
taps in other orders (the reference: 21 products left to right per pass; here banded matrix
products): relative errors of a few 1e-7 in Y (up to 100) and the Lab values, which the colour
pipeline's ^0.7 near 0 and the feature exponent amplify. Measured here: at most 2.2e-5 per
pixel and 3e-6 in the mean of 640x480 images; on the images below at most 5e-6 per pixel and
1.7e-4 in the mean (a flat image with one small spot: a small mean of many small values). A
1% change of the viewing distance (pixels per degree) or two channels swapped moves the map by
more than 1e-3, ten times the tolerance.
"""

from __future__ import annotations

import numpy as np
import pytest

from raytrace import config
from raytrace.io import flip as flip_module
from raytrace.io import srgb
from raytrace.io.flip import flip, mean_flip

flip_evaluator = pytest.importorskip("flip_evaluator")

PIXEL_TOL = 1e-4
MEAN_REL_TOL = 1e-3


def reference(a, b, ppd=None):
    """NVIDIA's LDR FLIP map and mean of two (H, W, 3) sRGB images in [0, 1]."""
    params = {} if ppd is None else {"ppd": ppd}
    fmap, mean, _ = flip_evaluator.evaluate(np.ascontiguousarray(a, np.float32),
                                            np.ascontiguousarray(b, np.float32), "LDR",
                                            applyMagma=False, parameters=params)
    return np.asarray(fmap)[:, :, 0], float(mean)


def shapes(h=150, w=70, shift=0):
    """A synthetic render: a gradient background, a disc, a bar and a thin line (edges),
    flat regions inside them; ``shift`` moves the disc right."""
    y, x = np.mgrid[0:h, 0:w].astype(np.float32)
    img = np.stack([x / w, y / h, 0.3 + 0.2 * (x + y) / (w + h)], axis=-1)
    disc = (x - 30 - shift) ** 2 + (y - 50) ** 2 < 18 ** 2
    img[disc] = (0.9, 0.2, 0.1)
    img[100:130, 10:60] = (0.1, 0.1, 0.8)
    img[:, 2 * w // 3] = 1.0
    return img.astype(np.float32)


def pairs():
    rng = np.random.default_rng(7)
    noise = rng.random((40, 53, 3)).astype(np.float32)
    flat = np.full((30, 33, 3), 0.5, np.float32)
    spot = flat.copy()
    spot[10:14, 20:23] = (0.52, 0.47, 0.55)
    return {
        "edges moved": (shapes(), shapes(shift=2)),
        "edges recoloured": (shapes(), np.clip(shapes() * (1.0, 0.95, 1.05), 0, 1)),
        "noise": (noise, np.clip(noise + rng.normal(0, 0.03, noise.shape), 0, 1)),
        "flat with a spot": (flat, spot),
        "black and white": (np.zeros((20, 20, 3), np.float32), np.ones((20, 20, 3), np.float32)),
    }


@pytest.mark.parametrize("name", list(pairs()))
def test_map_and_mean_match_nvidias_reference(name):
    a, b = pairs()[name]
    theirs, their_mean = reference(a, b)
    ours = flip(a, b)
    assert ours.shape == a.shape[:2] and ours.dtype == np.float32
    assert np.abs(ours - theirs).max() <= PIXEL_TOL
    assert mean_flip(a, b) == pytest.approx(their_mean, rel=MEAN_REL_TOL)
    assert their_mean > 1e-3            # a real difference, not two zeros agreeing
    assert np.all((ours >= 0) & (ours <= 1)) and np.isfinite(ours).all()


def test_bands_and_widths_off_the_block_size():
    # 150 rows: three bands of 64 (the last short, split over the two threads); 70 and 7
    # columns: 16-column blocks and a tail, and only a tail
    for w in (70, 7):
        a, b = shapes(w=w), shapes(w=w, shift=1)
        assert np.abs(flip(a, b) - reference(a, b)[0]).max() <= PIXEL_TOL


def test_identical_images_are_exactly_zero():
    a = shapes()
    assert not flip(a, a).any()
    assert not flip(a, a.copy()).any()


def test_linear_input_is_the_decoded_display_input():
    a, b = pairs()["edges recoloured"]
    lin = flip(srgb.decode(a), srgb.decode(b), linear=True)
    assert np.abs(lin - flip(a, b)).max() <= 1e-5


@pytest.mark.parametrize("perturb", ["ppd", "swapped channels"])
def test_a_wrong_observer_or_colour_order_fails_the_tolerance(perturb):
    a, b = pairs()["edges recoloured"]
    theirs, _ = reference(a, b)
    if perturb == "ppd":
        ours = flip(a, b, ppd=config.FLIP_PPD * 1.01)
    else:
        ours = flip(a[:, :, ::-1], b[:, :, ::-1])
    assert np.abs(ours - theirs).max() > 10 * PIXEL_TOL
    # and the reference itself agrees with the perturbed one when told the same
    if perturb == "ppd":
        assert np.abs(ours - reference(a, b, config.FLIP_PPD * 1.01)[0]).max() <= PIXEL_TOL


def test_kernels_follow_the_paper():
    f = flip_module._filters(config.FLIP_PPD)
    # radius ceil(3 sqrt(0.04 / (2 pi^2)) 67.02) = 10 pixels; the Gaussians sum to 1, the
    # derivative kernels' positive and negative weights to +1 and -1
    assert f["pad"] == 10
    for kernels in f["csf"][:2]:
        assert kernels[0]["weights"].sum() == pytest.approx(1.0, abs=1e-6)
    cz = f["csf"][2]
    assert np.outer(cz[0]["weights"], cz[0]["weights"]).sum() + np.outer(
        cz[1]["weights"], cz[1]["weights"]).sum() == pytest.approx(1.0, abs=1e-6)
    g, dg, ddg = f["features"]
    assert g["weights"].sum() * 116 == pytest.approx(1.0, abs=1e-6)
    for k in (dg, ddg):
        w = k["weights"]
        assert w[w > 0].sum() == pytest.approx(1.0, abs=1e-6)
        assert w[w < 0].sum() == pytest.approx(-1.0, abs=1e-6)
    # c_max: the HyAB^0.7 of pure green against pure blue, Hunt-adjusted (the reference's
    # computeMaxDistance, float32 there)
    assert f["cmax"] == pytest.approx(41.2, abs=0.1)


def test_srgb_transfer_functions_within_float32_rounding_of_the_formula():
    # within 3e-7 (2.5 float32 ulps at 1.0; the branch-free pieces cancel some bits near the
    # knees) and, below 1e-3, 5e-9: far under a 16-bit code step (1.5e-5)
    v = np.concatenate([np.linspace(0, 1, 100_001), np.linspace(0, 0.05, 10_001)])
    x = v.astype(np.float32).astype(np.float64)
    exact_dec = np.where(x <= 0.04045, x / 12.92, ((x + 0.055) / 1.055) ** 2.4)
    exact_enc = np.where(x <= 0.0031308, 12.92 * x, 1.055 * x ** (1 / 2.4) - 0.055)
    for ours, exact in ((srgb.decode(x.astype(np.float32)), exact_dec),
                        (srgb.encode(x.astype(np.float32)), exact_enc)):
        assert ours.dtype == np.float32
        err = np.abs(ours - exact)
        assert err.max() <= 3e-7 and err[exact < 1e-3].max() <= 5e-9
    # round trip of every 8-bit code
    codes = np.arange(256, dtype=np.float32) / 255
    assert np.abs(srgb.encode(srgb.decode(codes)) - codes).max() <= 3e-7
    table = srgb.decode_table(8)
    c = np.arange(256) / 255.0
    assert np.allclose(table, np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4),
                       rtol=6e-8, atol=0)
    assert srgb.decode_table(16).shape == (65536,) and srgb.decode_table(16)[-1] == 1.0


@pytest.mark.parametrize("row, col", [(20, 35), (73, 35), (74, 35), (75, 35), (149, 35),
                                      (100, 0), (100, 5), (100, 25), (100, 38), (100, 59),
                                      (100, 69)])
def test_identical_regions_are_skipped_and_equal_the_full_computation(row, col, monkeypatch):
    # one pixel of 150 x 70 differs; bands of 64 rows ([0, 64), [64, 128), [128, 150)) read
    # their rows +-pad (10): row 73 is the last that band [0, 64) reads, 74 the first it
    # does not; a band is skipped exactly when no row it reads differs, and in a band that
    # is not, only the 16-column blocks within reach of a differing column are filtered
    # (columns 0 and 69: the image's edges; 25 and 38: 10 from a block's edge, so that a
    # reach one column short drops a block; 59, 69: the last, 6-column, tail). Out of reach
    # both maps are exactly 0; within it they agree but for float32 rounding (OpenBLAS's
    # products of other widths round differently: at most 7e-6 measured)
    a = shapes()
    b = a.copy()
    b[row, col] = (0.2, 0.9, 0.4)
    h, p, band = a.shape[0], flip_module._filters(config.FLIP_PPD)["pad"], flip_module._BAND
    assert (p, band) == (10, 64)
    rows = flip_module.FlipRows(*[(img.shape[:2], _linear_rows(img)) for img in (a, b)])
    fast = rows.result()
    reads = [(y0, min(h, y0 + band)) for y0 in range(0, h, band)]
    expect_skipped = [y0 for y0, y1 in reads if not max(y0 - p, 0) <= row < min(y1 + p, h)]
    assert rows.skipped == len(expect_skipped) >= 1
    monkeypatch.setattr(flip_module.FlipRows, "skip_identical", False)
    full = flip(a, b)
    assert np.abs(fast - full).max() <= 2e-5
    for y0 in expect_skipped:
        assert not full[y0:y0 + band].any()
    # the pixel's reach is the filters' radius: the rows and columns within pad of it
    # differ, in every band that reads it (a skip one row or column too early would zero
    # the one 10 away), and nothing beyond, in both maps
    for m in (fast, full):
        near = m[max(row - p, 0):row + p + 1, max(col - p, 0):col + p + 1]
        assert (near.max(axis=1) > 0).all() and (near.max(axis=0) > 0).all()
        out = np.ones(m.shape, bool)
        out[max(row - p, 0):row + p + 1, max(col - p, 0):col + p + 1] = False
        assert not m[out].any()
    assert np.abs(fast - reference(a, b)[0]).max() <= PIXEL_TOL


def _linear_rows(img):
    lin = srgb.decode(img)

    def fill(y0, y1, out):
        np.copyto(out, lin[y0:y1].transpose(2, 0, 1))
    return fill


def test_map_is_the_same_on_one_thread_as_on_two(monkeypatch):
    # 300 rows: five bands, each thread keeping the rows its next band shares with its last
    # (taken from the top by the helper, from the bottom by the caller, meeting anywhere):
    # every row's values are computed alike wherever they are, so the maps are bit-identical
    a, b = shapes(h=300), shapes(h=300, shift=2)
    two = flip(a, b)

    class NoHelper:                         # the caller's thread takes every band, bottom up
        def __init__(self, fn, *args):
            pass

        def result(self):
            pass

        def join(self):
            pass

    monkeypatch.setattr(flip_module, "Background", NoHelper)
    assert np.array_equal(flip(a, b), two)
    assert np.abs(two - reference(a, b)[0]).max() <= PIXEL_TOL
