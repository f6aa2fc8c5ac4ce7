"""raytrace/io/png.py: PNG files without OpenImageIO, and the sRGB encoding of the "srgb" display.

The encoder is held to the IEC 61966-2-1 curve in float64 (exact rounding except within 1e-3
of a level of a rounding boundary) and to OpenImageIO's colour conversion, which it replaces
for 8-bit PNGs: at most 1 level apart, on at most 0.1% of the values of a dense ramp (OCIO
evaluates x^(1/2.4) with a fast approximation, relative error about 1.4e-5; the showcase render
differs on 103 of its 921,600 values). Files are read back by OpenImageIO, level for level.
"""

from __future__ import annotations

import subprocess
import sys
import zlib

import numpy as np
import OpenImageIO as oiio
import pytest

from raytrace.io import png
from raytrace.io.images import buffer, to_display, write_image


def srgb64(x):
    """The IEC 61966-2-1 encoding in float64, of x clamped to [0, 1]."""
    x = np.clip(np.asarray(x, np.float64), 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * x ** (1 / 2.4) - 0.055)


def ramp(n=200_000):
    """(1, n, 3) linear values: a dense ramp over [0, 1.05] and the toe (around the 0.0031308
    break), with the same values in the three channels."""
    x = np.concatenate([np.linspace(0.0, 1.05, n - n // 4, dtype=np.float32),
                        np.linspace(0.0, 0.01, n // 4, dtype=np.float32)])
    return np.repeat(x[None, :, None], 3, axis=2)


def oiio_levels(linear, channels=None):
    """8-bit levels of OpenImageIO's "srgb" conversion: what write_image wrote before png.py."""
    buf = buffer(np.clip(linear, 0.0, None).astype(np.float32), channels)
    out = oiio.ImageBufAlgo.clamp(to_display(buf, "srgb"), 0.0, 1.0)
    return np.asarray(out.get_pixels(oiio.UINT8)).reshape(linear.shape).astype(int)


def read_levels(path):
    """The file's 8-bit levels as stored (alpha straight: OpenImageIO would premultiply)."""
    config = oiio.ImageSpec()
    config.attribute("oiio:UnassociatedAlpha", 1)
    buf = oiio.ImageBuf(str(path), 0, 0, config)
    return np.asarray(buf.get_pixels(oiio.UINT8)).astype(int), buf.spec()


def oiio_file_levels(path, linear, channels=None):
    """The levels of the PNG that OpenImageIO writes of ``linear`` (write_image before png.py)."""
    from raytrace.io.images import _atomic_write

    buf = buffer(np.clip(linear, 0.0, None).astype(np.float32), channels)
    _atomic_write(oiio.ImageBufAlgo.clamp(to_display(buf, "srgb"), 0.0, 1.0), path, oiio.UINT8)
    return read_levels(path)[0].reshape(linear.shape)


def test_srgb_levels_are_the_iec_curve_rounded_to_nearest():
    x = ramp()
    levels = png.to_levels(png.srgb_encode(x)).astype(int)
    exact = 255.0 * srgb64(x)
    assert np.abs(levels - exact).max() <= 0.5 + 1e-3
    clear = np.abs(exact - np.floor(exact) - 0.5) > 1e-3      # not at a rounding boundary
    assert np.array_equal(levels[clear], np.floor(exact[clear] + 0.5))
    # both segments are exercised: the toe's 12.92 x, and 1.0 and above give 255
    assert (x <= 0.0031308).sum() > 10_000 and (levels[x >= 1.0] == 255).all()
    # NaN and negatives are 0 (no NaN reaches a file)
    bad = np.array([[[np.nan, -1.0, -np.inf]]], np.float32)
    assert png.to_levels(png.srgb_encode(bad)).tolist() == [[[0, 0, 0]]]


def test_srgb_levels_are_within_one_level_of_openimageio_on_few_values():
    x = ramp()
    mine = png.to_levels(png.srgb_encode(x)).astype(int)
    theirs = oiio_levels(x)
    diff = np.abs(mine - theirs)
    assert diff.max() <= 1 and np.count_nonzero(diff) <= 0.001 * diff.size
    # the comparison has teeth: a pure 2.4 power (no linear toe) or 2.2 are far off
    for wrong in (np.clip(x, 0, 1) ** (1 / 2.4), np.clip(x, 0, 1) ** (1 / 2.2)):
        assert np.abs(png.to_levels(wrong.astype(np.float32)).astype(int) - theirs).max() > 1


@pytest.mark.parametrize("shape,channels", [((7, 5, 3), None), ((1, 1, 3), None),
                                            ((6, 9, 1), ["Y"]), ((5, 4, 4), None),
                                            ((301, 300, 3), None)])   # two-thread deflate
def test_png_files_read_back_level_for_level(tmp_path, shape, channels):
    rng = np.random.default_rng(sum(shape))
    levels = rng.integers(0, 256, shape).astype(np.uint8)
    levels[0, 0] = 0
    levels[-1, -1] = 255
    path = tmp_path / "x.png"
    png.write_png(path, levels)
    back, spec = read_levels(path)
    assert np.array_equal(back.reshape(shape), levels)
    assert spec.get_string_attribute("oiio:ColorSpace") == "srgb_rec709_scene"
    assert spec.alpha_channel == (3 if shape[2] == 4 else -1)
    # every chunk's CRC holds and the zlib stream (one or two threads' halves) is whole
    data = path.read_bytes()
    assert data.startswith(png.SIGNATURE)
    at, kinds = 8, []
    while at < len(data):
        n = int.from_bytes(data[at:at + 4], "big")
        kind, body = data[at + 4:at + 8], data[at + 8:at + 8 + n]
        assert int.from_bytes(data[at + 8 + n:at + 12 + n], "big") == zlib.crc32(kind + body)
        kinds.append(kind)
        if kind == b"IDAT":
            raw = zlib.decompress(body)
            assert len(raw) == shape[0] * (1 + shape[1] * shape[2])
        at += 12 + n
    assert kinds == [b"IHDR", b"sRGB", b"gAMA", b"cHRM", b"IDAT", b"IEND"]


def test_write_image_png_matches_openimageio_within_one_level(tmp_path):
    """RGB and premultiplied RGBA (alpha 0, partial, 1 and above 1) as write_image wrote them
    through OpenImageIO: the colour un-premultiplied, encoded, stored with straight alpha."""
    rng = np.random.default_rng(3)
    rgb = rng.uniform(-0.1, 1.3, (40, 60, 3)).astype(np.float32)
    alpha = rng.uniform(0.0, 1.2, (40, 60, 1)).astype(np.float32)
    alpha[:10] = 0.0
    alpha[10:20] = 1.0
    rgba = np.concatenate([rng.uniform(0, 1, (40, 60, 3)).astype(np.float32) * alpha, alpha], -1)
    for image, channels in ((rgb, None), (rgba, None), (rgba, ["R", "G", "B", "A"])):
        path = tmp_path / "x.png"
        write_image(path, image, channels=channels)
        back, spec = read_levels(path)
        diff = np.abs(back.reshape(image.shape)
                      - oiio_file_levels(tmp_path / "oiio.png", image, channels))
        assert diff.max() <= 1 and np.count_nonzero(diff) <= 0.002 * diff.size
        assert spec.nchannels == image.shape[2]
    # a wrong alpha treatment (the premultiplied colour encoded as is) would be far off
    assert np.abs(png.to_levels(png.srgb_encode(rgba[..., :3])).astype(int)
                  - oiio_file_levels(tmp_path / "oiio.png", rgba)[..., :3]).max() > 1


def test_a_png_render_never_imports_openimageio(tmp_path):
    out = tmp_path / "x.png"
    code = ("import sys, numpy as np\nfrom raytrace.io.images import write_image\n"
            f"write_image({str(out)!r}, np.full((4, 4, 3), 0.5, np.float32))\n"
            "print('OpenImageIO' in sys.modules)")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert p.stdout.strip() == "False"
    assert (read_levels(out)[0] == 188).all()        # 255 * srgb(0.5) = 187.5 -> 188


@pytest.mark.parametrize("shape", [(480, 640, 3), (481, 333, 3), (700, 500, 1), (2, 50_000, 3),
                                   (150, 100, 3)])
def test_srgb_png_is_the_one_thread_file_byte_for_byte(shape):
    """srgb_png (two threads, bands of rows, each half's Up filter and deflate) writes exactly
    the bytes of encode_png(to_levels(srgb_encode(x))): odd heights (the halves' border row),
    heights not a multiple of the band, grey, two rows, an image below the two-thread size;
    NaN, infinities, negatives and values over 1 included."""
    rng = np.random.default_rng(sum(shape))
    x = (rng.random(shape, dtype=np.float32) * 1.3 - 0.1).astype(np.float32)
    x[0, 0, 0], x[-1, -1, -1], x[shape[0] // 2, 0, 0] = np.nan, np.inf, -np.inf
    data = png.srgb_png(x)
    assert data == png.encode_png(png.to_levels(png.srgb_encode(x)))


def test_srgb_png_border_row_is_filtered_against_the_row_above(tmp_path):
    """The second half's first row is the Up difference from the first half's last row: rows
    that differ only there read back as written (a filter from zero would shift that row)."""
    h, w = 600, 400
    x = np.full((h, w, 3), 0.2, np.float32)
    x[h // 2 - 1] = 0.9                       # the row above the second half
    png.write_srgb_png(tmp_path / "a.png", x)
    codes = png.read_png_codes(tmp_path / "a.png")
    np.testing.assert_array_equal(codes, png.to_levels(png.srgb_encode(x)))
