"""raytrace.io.compare and ``raytrace compare``: figures against hand-computed values, FLIP against
NVIDIA's reference implementation, the heat map, and the command's exit statuses."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest

from raytrace import config
from raytrace.cli.main import main
from raytrace.errors import SceneError
from raytrace.io.compare import Tolerance, compare_images, heat_map
from raytrace.io.images import read_image, write_image


def srgb_encode(x):
    """IEC 61966-2-1 sRGB encoding, written out to check OpenImageIO's colour management."""
    x = np.asarray(x, dtype=np.float64)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)


def srgb_decode(y):
    y = np.asarray(y, dtype=np.float64)
    return np.where(y <= 0.04045, y / 12.92, np.power((y + 0.055) / 1.055, 2.4))


def grey(value, h=100, w=100):
    return np.full((h, w, 3), value, dtype=np.float32)


def test_identical_images_pass_with_zero_error():
    img = np.random.default_rng(1).random((40, 50, 3)).astype(np.float32)
    c = compare_images(img, img)
    assert c.passed and c.verdict == "PASS"
    assert (c.mean_error, c.max_error, c.fail_pixels, c.warn_pixels,
            c.flip) == (0.0, 0.0, 0, 0, 0.0)
    assert c.psnr == math.inf and (c.width, c.height) == (50, 40)


def test_flip_bands_are_shared_between_threads_bit_for_bit_and_stop_for_equal_values(
        monkeypatch):
    """io/flip.FlipRows: whichever thread takes a band (its own from the start, the caller's
    after other work), the map is the whole image's as one band, bit for bit; images equal in
    display values (they differ only above 1) get FLIP 0, its bands stopped."""
    from raytrace.io import flip as flip_module

    rng = np.random.default_rng(4)
    h = 3 * flip_module._BAND + 7                       # four bands, the last short
    ref, tst = (rng.random((h, 30, 3), dtype=np.float32) for _ in range(2))
    rows = [((h, 30), lambda y0, y1, out, im=im: np.copyto(out, im[y0:y1].transpose(2, 0, 1)))
            for im in (ref, tst)]
    running = flip_module.FlipRows(*rows)
    sum(range(100_000))                                 # the caller busy meanwhile
    banded = running.result()
    monkeypatch.setattr(flip_module, "_BAND", h)
    assert np.array_equal(banded, flip_module.flip_rows(*rows))
    clipped = np.where(ref > 0.9, np.float32(1.0), ref)
    bright = np.where(ref > 0.9, np.float32(2.5), ref)            # changed only above 1
    c = compare_images(clipped, bright)
    assert c.max_error == 0.0 and c.flip == 0.0 and c.passed


@pytest.mark.parametrize("count, passes", [(50, True), (51, False)])
def test_fail_percent_counts_pixels_not_channels(count, passes):
    # 10,000 pixels, limit 0.5% = 50 pixels: each changed pixel moves all three channels
    ref = grey(0.2)
    test = ref.copy()
    test.reshape(-1, 3)[:count] += 0.01
    c = compare_images(ref, test, Tolerance(fail=0.004, fail_percent=0.5, space="linear",
                                            neighbourhood=math.inf))
    assert c.fail_pixels == count and c.passed is passes and c.too_many_pixels is not passes
    assert c.fail_fraction_percent == pytest.approx(count / 100)
    assert c.mean_error == pytest.approx(0.01 * count / 10_000, rel=1e-4)
    assert c.max_error == pytest.approx(0.01, rel=1e-4)
    assert c.rms_error == pytest.approx(0.01 * math.sqrt(count / 10_000), rel=1e-4)


def test_max_location_and_psnr():
    ref = grey(0.5, 30, 40)
    test = ref.copy()
    test[7, 31, 2] += 0.25                       # y=7, x=31, channel B
    c = compare_images(ref, test, Tolerance(space="linear", neighbourhood=math.inf))
    assert c.max_at == (31, 7, "B") and c.max_error == pytest.approx(0.25)
    mse = 0.25 ** 2 / (30 * 40 * 3)
    assert c.psnr == pytest.approx(10 * math.log10(1.0 / mse), rel=1e-4)
    assert c.fail_pixels == 1 and c.passed          # 1 of 1,200 pixels: under 0.2%


def test_neighbourhood_test_catches_a_change_confined_to_a_few_pixels():
    # one channel of one pixel off by 0.1: 1 of 10,000 pixels, but its 3x3 mean is 0.1 / 3 / 9
    ref = grey(0.5)
    test = ref.copy()
    test[40, 60, 0] += 0.1
    c = compare_images(ref, test, Tolerance(space="linear"))
    assert c.fail_pixels == 1 and not c.too_many_pixels
    assert c.neighbourhood_max == pytest.approx(0.1 / 27, rel=1e-4)
    assert abs(c.neighbourhood_at[0] - 60) <= 1 and abs(c.neighbourhood_at[1] - 40) <= 1
    assert c.too_strong_somewhere and not c.passed
    assert "worst 3x3 mean error 0.0037 (limit 0.001) around (x=" in c.summary()
    assert compare_images(ref, test, Tolerance(space="linear", neighbourhood=0.004)).passed
    # at the border the edge pixels repeat (OpenImageIO's convolve): a corner pixel fills 4 of
    # the 9 places of the window centred on it
    corner = ref.copy()
    corner[0, 0, :] += 0.09
    assert (compare_images(ref, corner, Tolerance(space="linear")).neighbourhood_max
            == pytest.approx(0.04, rel=1e-4))


def test_display_space_compares_srgb_encoded_values():
    # linear values chosen so that their sRGB encodings differ by exactly 0.01 and 0.003
    base = srgb_encode(0.2)
    ref = grey(0.2)
    fail = grey(float(srgb_decode(base + 0.01)))
    warn = grey(float(srgb_decode(base + 0.003)))
    c = compare_images(ref, fail)
    assert c.max_error == pytest.approx(0.01, abs=2e-6) and c.fail_pixels == 10_000 and not c.passed
    c = compare_images(ref, warn, Tolerance(neighbourhood=math.inf))
    assert c.max_error == pytest.approx(0.003, abs=2e-6)
    assert (c.fail_pixels, c.warn_pixels, c.passed, c.verdict) == (0, 10_000, True, "WARN")
    # in linear values the same pair differs by much less than in display values near black
    assert compare_images(ref, fail, Tolerance(space="linear")).max_error < 0.01


def test_display_space_clamps_and_linear_space_does_not():
    ref, test = grey(2.0, 10, 10), grey(3.0, 10, 10)
    assert compare_images(ref, test).max_error == 0.0
    assert compare_images(ref, test, Tolerance(space="linear")).max_error == pytest.approx(1.0)


def test_non_finite_pixels_fail():
    ref = grey(0.3, 20, 20)
    test = ref.copy()
    test[3, 4, 1] = np.nan
    test[5, 6, 0] = np.inf
    c = compare_images(ref, test)
    assert c.nonfinite_pixels == 2 and not c.passed and "2 non-finite pixels" in c.summary()


def test_size_and_channel_mismatches_are_errors():
    with pytest.raises(SceneError, match=r"b\.exr: size mismatch: 10x8 \(a\.exr\) vs 10x9"):
        compare_images(grey(0, 8, 10), grey(0, 9, 10), names=("a.exr", "b.exr"))
    with pytest.raises(SceneError, match="channel mismatch"):
        compare_images(grey(0, 8, 10), np.zeros((8, 10, 1), np.float32))


def test_flip_matches_nvidia_reference_implementation():
    """compare_images' FLIP (io/flip.py) against NVIDIA's own (flip-evaluator), on a render
    and the render with its highlight exponent changed (tests/test_flip.py: per pixel)."""
    flip_evaluator = pytest.importorskip("flip_evaluator")
    from dataclasses import replace

    from raytrace.framing import load_scene
    from raytrace.io import srgb
    from raytrace.pipeline.render import render
    from raytrace.testing.suite import SCENES

    scene = load_scene(SCENES / "sphere.yaml").with_image(width=96, height=72, samples=1)
    mats = {k: replace(m, exponent=m.exponent * 0.5) for k, m in scene.materials.items()}
    a, b = render(scene), render(replace(scene, materials=mats))
    ours = compare_images(a, b).flip
    da, db = (srgb.encode(np.clip(x, 0, 1)) for x in (a, b))
    _, theirs, _ = flip_evaluator.evaluate(da, db, "LDR", applyMagma=False)
    assert ours > 0.003 and ours == pytest.approx(theirs, rel=1e-4)


# --------------------------------------------------------------------------------------------
# The figures of the code before (OpenImageIO's): the same within OpenImageIO's colour
# conversion's error. Its sRGB encoding is approximate (up to 1e-5 off the formula, measured;
# ours within 3e-7, tests/test_flip.py), so display values, and with them the mean, RMS and
# largest error and the 3x3 figure, move by up to 2e-5; a pixel's fail/warn verdict moves only
# when its difference is that close to the threshold; its FLIP_diff agrees with NVIDIA's to
# 1e-3 in the mean (the test that stood here), ours to 1e-4.
# --------------------------------------------------------------------------------------------

FIGURE_TOL = 2e-5


def oiio_figures(ref, tst, tolerance):
    """The figures as the code before computed them, with OpenImageIO (display space)."""
    import OpenImageIO as oiio

    from raytrace.io.images import buffer, to_display

    a = to_display(buffer(np.clip(ref, 0, 1).astype(np.float32), None))
    b = to_display(buffer(np.clip(tst, 0, 1).astype(np.float32), None))
    r = oiio.ImageBufAlgo.compare(b, a, tolerance.fail, tolerance.warn)
    diff = oiio.ImageBufAlgo.absdiff(a, b)
    mean = oiio.ImageBufAlgo.channel_sum(diff, (1 / 3, 1 / 3, 1 / 3))
    box = oiio.ImageBufAlgo.convolve(mean, oiio.ImageBufAlgo.make_kernel("box", 3, 3))
    box = box.get_pixels(oiio.FLOAT)[:, :, 0]
    flip = oiio.ImageBufAlgo.FLIP_diff(a, b, hdr=0).get_pixels(oiio.FLOAT)[:, :, 0].mean()
    d = np.abs(a.get_pixels(oiio.FLOAT) - b.get_pixels(oiio.FLOAT)).max(axis=2)
    return {"mean": r.meanerror, "rms": r.rms_error, "max": r.maxerror,
            "max_at": (r.maxx, r.maxy, "RGB"[r.maxc]), "psnr": r.PSNR, "fail": r.nfail,
            "warn": r.nwarn, "box": float(box.max()), "flip": float(flip),
            "near_fail": int(np.count_nonzero(np.abs(d - tolerance.fail) <= FIGURE_TOL)),
            "near_warn": int(np.count_nonzero(np.abs(d - tolerance.warn) <= FIGURE_TOL))}


def assert_like_before(c, old):
    assert c.mean_error == pytest.approx(old["mean"], abs=FIGURE_TOL)
    assert c.rms_error == pytest.approx(old["rms"], abs=FIGURE_TOL)
    assert c.max_error == pytest.approx(old["max"], abs=FIGURE_TOL)
    assert c.neighbourhood_max == pytest.approx(old["box"], abs=FIGURE_TOL)
    assert abs(c.fail_pixels - old["fail"]) <= old["near_fail"]
    assert abs(c.warn_pixels - old["warn"]) <= old["near_warn"]
    assert c.flip == pytest.approx(old["flip"], rel=1e-3)
    # PSNR = 10 log10(1 / RMS^2): the RMS's tolerance, relative, times 20 / ln 10
    assert c.psnr == pytest.approx(old["psnr"], abs=20 / math.log(10) * FIGURE_TOL / c.rms_error)


@pytest.mark.parametrize("case", ["noise", "gradient and noise", "one changed block"])
def test_figures_match_the_openimageio_figures_of_before(case):
    rng = np.random.default_rng(5)
    y, x = np.mgrid[0:60, 0:80] / np.array([60.0, 80.0])[:, None, None]
    gradient = np.stack([x, y, 0.5 * (x + y)], axis=-1).astype(np.float32)
    ref = {"noise": rng.uniform(0.0, 1.2, (60, 80, 3)), "gradient and noise": gradient,
           "one changed block": gradient}[case].astype(np.float32)
    if case == "one changed block":
        tst = ref.copy()
        tst[20:30, 30:50] *= 0.8
    else:
        tst = np.clip(ref + rng.normal(0, 0.01, ref.shape), 0, None).astype(np.float32)
    tolerance = Tolerance()
    c = compare_images(ref, tst, tolerance)
    old = oiio_figures(ref, tst, tolerance)
    assert_like_before(c, old)
    if case == "one changed block":       # one clear largest difference: the same pixel
        assert c.max_at == old["max_at"]


def test_png_figures_are_the_codes_exactly_and_match_before(tmp_path):
    """Two 8-bit PNGs: the display values are the codes / 255, so the largest error is a
    number of 8-bit levels and the mean error the mean level difference / 255, exactly; the
    figures of before (OpenImageIO's decoding, then encoding again) are within FIGURE_TOL."""
    from raytrace.io.compare import compare_files
    from raytrace.io.images import read_stored

    rng = np.random.default_rng(6)
    y, x = np.mgrid[0:48, 0:64] / np.array([48.0, 64.0])[:, None, None]
    image = np.stack([x, y, 0.5 * (x + y)], axis=-1).astype(np.float32)
    pa, pb = tmp_path / "a.png", tmp_path / "b.png"
    write_image(pa, image)
    write_image(pb, np.clip(image + rng.normal(0, 0.004, image.shape), 0, 1))
    ka, kb = (read_stored(p).codes.astype(np.int64) for p in (pa, pb))
    levels = np.abs(ka - kb)
    c = compare_files(pa, pb)
    assert c.max_error == pytest.approx(levels.max() / 255, rel=1e-7)
    assert c.mean_error == pytest.approx(levels.mean() / 255, rel=1e-6)
    assert c.rms_error == pytest.approx(math.sqrt((levels ** 2).mean()) / 255, rel=1e-6)
    worst = levels.max(axis=2)
    assert c.fail_pixels == np.count_nonzero(worst / 255 > config.COMPARE_FAIL)
    assert c.warn_pixels == np.count_nonzero(worst / 255 > config.COMPARE_WARN)
    assert c.max_at[:2] == np.unravel_index(np.argmax(levels), levels.shape)[1::-1]
    old_linear = [oiio_read_linear(p) for p in (pa, pb)]
    assert_like_before(c, oiio_figures(*old_linear, Tolerance()))
    # the same files through their linear values (compare_images) give the same figures
    same = compare_images(read_image(pa), read_image(pb))
    for name in ("mean_error", "rms_error", "max_error", "neighbourhood_max", "flip"):
        assert getattr(same, name) == pytest.approx(getattr(c, name), rel=1e-5, abs=1e-7)
    assert (same.fail_pixels, same.warn_pixels, same.max_at) == (c.fail_pixels,
                                                                 c.warn_pixels, c.max_at)


def oiio_read_linear(path):
    """read_image as it was: OpenImageIO reads the PNG as float and its colour management
    decodes sRGB."""
    import OpenImageIO as oiio

    from raytrace.io.images import LINEAR, SRGB

    buf = oiio.ImageBuf(str(path))
    buf.read(0, 0, True, oiio.FLOAT)
    return oiio.ImageBufAlgo.colorconvert(buf, SRGB, LINEAR).get_pixels(oiio.FLOAT)


def test_ties_for_the_largest_difference_go_to_the_first_pixel_as_openimageio_did():
    ref = grey(0.5, 8, 9)
    test = ref.copy()
    test[2, 7, 1] = test[5, 1, 0] = test[2, 7, 2] = 0.75      # three equal largest
    c = compare_images(ref, test, Tolerance(space="linear", neighbourhood=math.inf))
    assert c.max_at == (7, 2, "G")
    import OpenImageIO as oiio

    from raytrace.io.images import buffer
    r = oiio.ImageBufAlgo.compare(buffer(test, None), buffer(ref, None), 0.004, 0.001)
    assert (r.maxx, r.maxy, r.maxc) == (7, 2, 1)


def test_png_codes_are_read_once_and_other_files_as_before(tmp_path):
    from raytrace.io.images import read_stored

    rng = np.random.default_rng(8)
    image = rng.random((10, 12, 3)).astype(np.float32)
    for bits in (8, 16):
        p = tmp_path / f"x{bits}.png"
        write_image(p, image, bit_depth=bits)
        stored = read_stored(p)
        assert stored.codes.dtype == (np.uint8 if bits == 8 else np.uint16)
        assert stored.bits == bits and stored.shape == (10, 12, 3)
        # read_image decodes the codes exactly (OpenImageIO's colour conversion, before, was
        # within 2.5e-5 of the formula)
        v = stored.codes / (2.0 ** bits - 1)
        exact = np.where(v <= 0.04045, v / 12.92, ((v + 0.055) / 1.055) ** 2.4)
        assert np.abs(read_image(p) - exact).max() <= 1e-7
        assert np.abs(read_image(p) - oiio_read_linear(p)).max() <= 2.5e-5
    # RGBA PNGs (premultiplied on reading) and EXRs: the float path, as before
    rgba = np.concatenate([image, np.full((10, 12, 1), 0.5, np.float32)], axis=2)
    write_image(tmp_path / "a.png", rgba, channels=["R", "G", "B", "A"])
    write_image(tmp_path / "x.exr", image)
    for name in ("a.png", "x.exr"):
        stored = read_stored(tmp_path / name)
        assert stored.codes is None and stored.pixels.dtype == np.float32
    assert np.abs(read_image(tmp_path / "x.exr") - image).max() <= 1e-3    # half floats


def test_heat_map_is_dark_where_equal_and_bright_at_the_fail_threshold():
    ref = grey(0.5, 10, 10)
    test = ref.copy()
    test[2, 3] = float(srgb_decode(srgb_encode(0.5) + 2 * config.COMPARE_FAIL))   # over: full scale
    test[6, 7] = float(srgb_decode(srgb_encode(0.5) + 0.5 * config.COMPARE_FAIL))  # half way
    hm = heat_map(ref, test)
    assert hm.shape == (10, 10, 3)
    lum = hm.sum(axis=2)
    assert lum[0, 0] < 0.01 and lum[2, 3] > 2.0 and 0.05 < lum[6, 7] < lum[2, 3]
    assert np.count_nonzero(lum > 0.01) == 2


# --------------------------------------------------------------------------------------------
# The command
# --------------------------------------------------------------------------------------------

def run(*args):
    """The command in a fresh interpreter: exit status, stdout and stderr end to end."""
    return subprocess.run([sys.executable, "-m", "raytrace", "compare", *map(str, args)],
                          capture_output=True, text=True)


def run_here(capsys, *args):
    """The command in this process (cheaper): (exit status, stdout, stderr)."""
    try:
        status = main(["compare", *map(str, args)])
    except SystemExit as exc:          # argparse's usage errors
        status = exc.code
    out = capsys.readouterr()
    return status, out.out, out.err


@pytest.fixture
def images(tmp_path):
    ref = np.random.default_rng(2).uniform(0.05, 0.9, (60, 80, 3)).astype(np.float32)
    slight = ref.copy()
    # 9 scattered pixels (0.19%: under the 0.2% limit) brighter by 0.005 in display values:
    # their 3x3 means are 0.005 / 9, under the 1e-3 limit
    rows, cols = np.meshgrid([10, 30, 50], [10, 40, 70], indexing="ij")
    slight[rows, cols] = srgb_decode(srgb_encode(ref[rows, cols]) + 0.005)
    changed = ref.copy()
    changed[10:20, 10:30] *= 1.5               # 200 pixels (4.2%)
    paths = {}
    for name, img in (("ref", ref), ("slight", slight), ("changed", changed)):
        paths[name] = tmp_path / f"{name}.exr"
        write_image(paths[name], img)
    paths["png"] = tmp_path / "ref.png"
    write_image(paths["png"], ref)
    paths["small"] = tmp_path / "small.exr"
    write_image(paths["small"], ref[:50])
    return paths


def test_cli_pass(images):
    r = run(images["ref"], images["slight"])
    assert r.returncode == 0, r.stderr
    assert "pixels over fail 0.004: 9 (0.188%, limit 0.2%)" in r.stdout
    assert "PSNR" in r.stdout and "FLIP mean" in r.stdout and r.stdout.rstrip().endswith("WARN")


def test_cli_png_against_exr(images, capsys):
    # The PNG is 8-bit sRGB: every pixel within half a level (0.00196) of the EXR in display
    # values, so no pixel fails; but that rounding averages ~1e-3 over any 3x3 pixels of this
    # noise image, over the default 3x3 limit, so comparing with a PNG takes a looser one.
    status, out, err = run_here(capsys, images["ref"], images["png"])
    assert "pixels over fail 0.004: 0 " in out, out + err
    assert float(out.split("max ")[1].split()[0]) <= 0.5 / 255 + 2e-4
    assert status == 1 and out.rstrip().endswith("FAIL")
    assert run_here(capsys, images["ref"], images["png"], "--neighbourhood", "2.5e-3")[0] == 0


def test_cli_fail_and_diff_heat_map(images, tmp_path):
    diff = tmp_path / "diff.png"
    r = run(images["ref"], images["changed"], "--diff", diff)
    assert r.returncode == 1, r.stderr
    assert ("pixels over fail 0.004: 200 (4.167%, limit 0.2%)" in r.stdout
            and r.stdout.rstrip().endswith(diff.name))
    hm = read_image(diff).sum(axis=2)
    assert hm.shape == (60, 80)
    changed = np.zeros((60, 80), bool)
    changed[10:20, 10:30] = True
    assert hm[changed].min() > 1.0 and hm[~changed].max() < 0.01


def test_cli_thresholds_from_flags(images, capsys):
    # 4.2% of pixels changed, strongly: it takes both limits raised (or off) to pass
    assert run_here(capsys, images["ref"], images["changed"], "--failpercent", "5")[0] == 1
    assert run_here(capsys, images["ref"], images["changed"], "--failpercent", "5",
                    "--neighbourhood", "inf")[0] == 0
    assert run_here(capsys, images["ref"], images["changed"], "--fail", "1.0", "--neighbourhood",
                    "0.5")[0] == 0
    assert run_here(capsys, images["ref"], images["slight"], "--failpercent", "0.1")[0] == 1
    assert run_here(capsys, images["ref"], images["slight"], "--neighbourhood", "5e-4")[0] == 1
    status, out, _ = run_here(capsys, images["ref"], images["slight"], "--linear",
                              "--neighbourhood", "0.01")
    assert status == 0 and "compared in linear values" in out


def test_cli_bad_input_exits_2_with_one_line(images, tmp_path):
    diff = tmp_path / "d.png"
    r = run(images["ref"], tmp_path / "nope.exr", "--diff", diff)
    assert r.returncode == 2 and r.stdout == "" and not diff.exists()
    assert r.stderr == f"raytrace: error: {tmp_path / 'nope.exr'}: no such image file\n"


@pytest.mark.parametrize("case", ["size", "bad-flag", "bad-diff", "not-an-image"])
def test_cli_bad_inputs(images, tmp_path, capsys, case):
    diff = tmp_path / "d.png"
    junk = tmp_path / "junk.png"
    junk.write_text("not a PNG")
    args = {"size": (images["ref"], images["small"], "--diff", diff),
            "bad-flag": (images["ref"], images["slight"], "--fail", "-1"),
            "bad-diff": (images["ref"], images["slight"], "--diff", tmp_path / "d.txt"),
            "not-an-image": (junk, images["ref"], "--diff", diff)}[case]
    status, out, err = run_here(capsys, *args)
    assert status == 2 and out == "" and not diff.exists()
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    expect = {"size": "small.exr: size mismatch: 80x60",
              "bad-flag": "fail must be a finite number >= 0",
              "bad-diff": "d.txt: the heat map must end in",
              "not-an-image": "junk.png: cannot read image"}[case]
    assert expect in err


def _png(path, rows, width, depth, colour, kinds, height=None):
    """A PNG by hand: ``rows`` (H, W * bytes per pixel) uint8 raw bytes, each row filtered with
    its kind (0 None, 1 Sub, 2 Up, 4 Paeth: written as if None, for a reader to refuse)."""
    import struct
    import zlib

    h = rows.shape[0]
    bpp = {0: 1, 2: 3, 6: 4}[colour] * depth // 8
    out = []
    for y in range(h):
        row = rows[y].astype(np.int16)
        if kinds[y] == 1:
            row = row - np.concatenate([np.zeros(bpp, np.int16), row[:-bpp]])
        elif kinds[y] == 2 and y:
            row = row - rows[y - 1]
        out.append(bytes([kinds[y]]) + (row % 256).astype(np.uint8).tobytes())

    def chunk(kind, body):
        return (struct.pack(">I", len(body)) + kind + body
                + struct.pack(">I", zlib.crc32(body, zlib.crc32(kind))))

    data = (b"\x89PNG\r\n\x1a\n"
            + chunk(b"IHDR", struct.pack(">IIBBBBB", width, height or h, depth, colour, 0, 0, 0))
            + chunk(b"IDAT", zlib.compress(b"".join(out))) + chunk(b"IEND", b""))
    path.write_bytes(data)


def test_png_reader_without_openimageio_agrees_with_it_or_declines(tmp_path):
    import OpenImageIO as oiio

    from raytrace.io.png import read_png_codes

    rng = np.random.default_rng(9)

    def oiio_codes(p, fmt=oiio.UINT8):
        buf = oiio.ImageBuf(str(p))
        return buf.get_pixels(fmt).reshape(buf.spec().height, buf.spec().width, -1)

    # io/png.py's files (the Up filter), RGB and grey
    for name, image in (("rgb.png", rng.random((21, 34, 3))), ("grey.png", rng.random((9, 5, 1)))):
        write_image(tmp_path / name, image.astype(np.float32))
        ours = read_png_codes(tmp_path / name)
        assert ours is not None and np.array_equal(ours, oiio_codes(tmp_path / name))
    # None, Sub and Up rows mixed; 16 bits, big-endian
    raw8 = rng.integers(0, 256, (6, 7 * 3), dtype=np.uint8)
    _png(tmp_path / "mixed.png", raw8, 7, 8, 2, [1, 0, 2, 1, 2, 0])
    assert np.array_equal(read_png_codes(tmp_path / "mixed.png"), raw8.reshape(6, 7, 3))
    assert np.array_equal(oiio_codes(tmp_path / "mixed.png"), raw8.reshape(6, 7, 3))
    raw16 = rng.integers(0, 256, (5, 4 * 6), dtype=np.uint8)
    _png(tmp_path / "deep.png", raw16, 4, 16, 2, [2] * 5)
    ours = read_png_codes(tmp_path / "deep.png")
    assert ours.dtype == np.uint16
    assert np.array_equal(ours, oiio_codes(tmp_path / "deep.png", oiio.UINT16))
    # declined: a Paeth row, alpha, a damaged chunk; read_stored then asks OpenImageIO
    from raytrace.io.images import read_stored

    _png(tmp_path / "paeth.png", raw8, 7, 8, 2, [2, 4, 2, 2, 2, 2])
    _png(tmp_path / "alpha.png", rng.integers(0, 256, (3, 8), dtype=np.uint8), 2, 8, 6, [0] * 3)
    bad = bytearray((tmp_path / "mixed.png").read_bytes())
    bad[-20] ^= 0xFF                                   # inside IDAT: its CRC no longer holds
    (tmp_path / "bad.png").write_bytes(bytes(bad))
    for name in ("paeth.png", "alpha.png", "bad.png"):
        assert read_png_codes(tmp_path / name) is None
    stored = read_stored(tmp_path / "paeth.png")        # OpenImageIO reads what it wrote as None
    assert stored.codes is not None and stored.codes.shape == (6, 7, 3)
    assert read_stored(tmp_path / "alpha.png").codes is None


def test_png_reader_reads_many_pieces_and_declines_streams_of_the_wrong_length(tmp_path):
    """io/png.py inflates a few rows at a time: an image of several pieces reads as
    OpenImageIO reads it; a stream with a row less or more than the header says is declined."""
    import OpenImageIO as oiio

    from raytrace.io import png

    rng = np.random.default_rng(3)
    image = rng.random((2 * png._READ_PIECE // (1 + 90 * 3) + 5, 90, 3)).astype(np.float32)
    write_image(tmp_path / "tall.png", image)
    buf = oiio.ImageBuf(str(tmp_path / "tall.png"))
    assert np.array_equal(png.read_png_codes(tmp_path / "tall.png"),
                          buf.get_pixels(oiio.UINT8).reshape(image.shape))
    raw = rng.integers(0, 256, (6, 7 * 3), dtype=np.uint8)
    _png(tmp_path / "exact.png", raw, 7, 8, 2, [2] * 6, height=6)
    _png(tmp_path / "short.png", raw, 7, 8, 2, [2] * 6, height=7)
    _png(tmp_path / "long.png", raw, 7, 8, 2, [2] * 6, height=5)
    assert np.array_equal(png.read_png_codes(tmp_path / "exact.png"), raw.reshape(6, 7, 3))
    assert png.read_png_codes(tmp_path / "short.png") is None
    assert png.read_png_codes(tmp_path / "long.png") is None
