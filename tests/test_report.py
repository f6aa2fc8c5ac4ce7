"""The HTML page of failed comparisons (raytrace.io.report): ``raytrace compare --report`` for one
pair, its content parsed, and the page rendered by a real browser (headless Chromium) with the
pixels of the screenshot checked: the three images side by side where the page puts them, and
the wipe showing the render or the reference as the page's script sets it."""

from __future__ import annotations

import base64
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from test_plugin import parse_page

from raytrace.cli.main import main as cli
from raytrace.io.compare import compare_files
from raytrace.io.images import read_image, write_image
from raytrace.io.report import DISPLAY_WIDTH, display_size

W, H = 64, 48
RED, BLUE = (1.0, 0.0, 0.0), (0.0, 0.0, 1.0)


def solid(color, w=W, h=H):
    return np.broadcast_to(np.asarray(color, np.float32), (h, w, 3)).copy()


@pytest.fixture
def pair(tmp_path):
    """A red reference and a blue test (every pixel fails), and a near pair (a few pixels off)."""
    ref, test = tmp_path / "ref.png", tmp_path / "test.exr"
    write_image(ref, solid(RED))
    write_image(test, solid(BLUE))
    return ref, test


def decode(src: str, tmp: Path, name: str) -> np.ndarray:
    assert src.startswith("data:image/png;base64,"), src[:40]
    path = tmp / f"{name}.png"
    path.write_bytes(base64.b64decode(src.split(",", 1)[1]))
    return read_image(path)


def test_compare_report_is_one_self_contained_page(pair, tmp_path, capsys):
    ref, test = pair
    out = tmp_path / "out" / "report.html"
    assert cli(["compare", str(ref), str(test), "--report", str(out)]) == 1
    assert f"report:    {out}" in capsys.readouterr().out
    page = parse_page(out)
    assert len(page.sections) == 1
    section = page.sections[0]
    images = {k: decode(v["src"], tmp_path, k) for k, v in section["images"].items()}
    # the previews are the display encodings: the reference PNG's own pixels, the EXR's sRGB PNG
    assert np.array_equal(images["reference"], read_image(ref))
    assert np.allclose(images["render"], solid(BLUE), atol=1e-4)      # sRGB decoding: 1.00002
    # all at fail
    assert np.allclose(images["diff"], images["diff"][0, 0]) and images["diff"][0, 0].min() > 0.5
    for v in section["images"].values():
        assert (int(v["width"]), int(v["height"])) == display_size(W, H) == (DISPLAY_WIDTH,
                                                                             DISPLAY_WIDTH * H // W)
    c = compare_files(ref, test)
    f = section["figures"]
    assert f["fail_pixels"] == c.fail_pixels == W * H
    assert f["neighbourhood_max"] == pytest.approx(c.neighbourhood_max, rel=1e-12)
    assert (f["flip"] == pytest.approx(c.flip, rel=1e-12) and f["max_error"]
            == pytest.approx(c.max_error, rel=1e-12))
    text = out.read_text(encoding="utf-8")
    assert "src=\"data:image/png" in text and "http" not in text   # nothing outside the file
    assert f"cp {test} {ref}" not in text  # formats differ: no copy to offer


def test_compare_report_of_matching_images_says_so_and_offers_the_copy(tmp_path):
    a, b = tmp_path / "a.exr", tmp_path / "b.exr"
    image = solid((0.2, 0.4, 0.6))
    write_image(a, image)
    write_image(b, image)
    out = tmp_path / "same.html"
    assert cli(["compare", str(a), str(b), "--report", str(out)]) == 0
    text = out.read_text(encoding="utf-8")
    assert "images match (PASS)" in text and f"cp {b} {a}" in text
    assert parse_page(out).sections[0]["figures"]["fail_pixels"] == 0


def test_compare_report_must_be_html(pair, tmp_path, capsys):
    ref, test = pair
    assert cli(["compare", str(ref), str(test), "--report", str(tmp_path / "r.png")]) == 2
    assert "the report must end in .html" in capsys.readouterr().err
    assert not (tmp_path / "r.png").exists()


CHROMIUM = (shutil.which("chromium") or shutil.which("chromium-browser")
            or shutil.which("google-chrome"))


def screenshot(page: Path, tmp: Path, query: str = "", size=(1600, 900)) -> np.ndarray:
    shot = tmp / f"shot{len(list(tmp.glob('shot*')))}.png"
    cmd = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu",
           "--disable-background-networking",
           "--disable-component-update", "--disable-sync", "--no-first-run", "--hide-scrollbars",
           f"--user-data-dir={tmp / 'profile'}", f"--screenshot={shot}",
           f"--window-size={size[0]},{size[1]}",
           "--force-device-scale-factor=1", page.resolve().as_uri() + query]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    assert shot.is_file(), done.stderr[-2000:]
    from PIL import Image

    return np.asarray(Image.open(shot).convert("RGB")).astype(np.int16)


def boxes(shot: np.ndarray, color) -> list[tuple[int, int, int, int]]:
    """Column runs of pixels of ``color`` (8-bit, within 8 levels): (x0, x1, y0, y1) each."""
    mask = np.all(np.abs(shot - np.asarray(color)) <= 8, axis=2)
    cols = np.flatnonzero(mask.sum(axis=0) >= 10)
    runs, start = [], None
    for i, x in enumerate(cols):
        if start is None:
            start = x
        if i + 1 == len(cols) or cols[i + 1] != x + 1:
            rows = np.flatnonzero(mask[:, start:x + 1].any(axis=1))
            runs.append((int(start), int(x) + 1, int(rows[0]), int(rows[-1]) + 1))
            start = None
    return runs


@pytest.mark.skipif(CHROMIUM is None,
                    reason="headless Chromium is not installed (Debian: apt-get install chromium)")
def test_the_page_in_a_real_browser(pair, tmp_path):
    """Chromium renders the page: reference (red), render (blue) and heat map (magma's pale
    yellow at the fail threshold) side by side at the page's display size, in that order on one
    band, then the wipe: render left of the line, reference right; ``?show=render`` makes the
    script move the line so the wipe is all render, ``?show=reference`` all reference."""
    ref, test = pair
    out = tmp_path / "report.html"
    assert cli(["compare", str(ref), str(test), "--report", str(out)]) == 1
    w, h = display_size(W, H)
    yellow = np.round(255 * read_image_srgb_of_heat_top()).astype(int)

    shot = screenshot(out, tmp_path)
    red, blue, pale = boxes(shot, (255, 0, 0)), boxes(shot, (0, 0, 255)), boxes(shot, yellow)
    assert len(red) == 2 and len(blue) == 2 and len(pale) == 1, (red, blue, pale)
    (r0, r1), (b0, b1), p = red, blue, pale[0]
    for box in (r0, b0, p):                    # the three images at full display size
        assert (box[1] - box[0], box[3] - box[2]) == (w, h), box
    assert r0[0] < b0[0] < p[0] < b1[0] < r1[0]  # reference, render, heat map, wipe
    assert r0[2] == b0[2] == p[2] == b1[2] == r1[2]                  # one band
    assert b1[1] == r1[0] and b1[1] - b1[0] == w // 2 == r1[1] - r1[0]   # the wipe's halves

    for query, color in (("?show=render", (0, 0, 255)), ("?show=reference", (255, 0, 0))):
        shot = screenshot(out, tmp_path, query)
        runs = boxes(shot, color)
        assert len(runs) == 2 and runs[1][1] - runs[1][0] == w, (query, runs)   # the whole wipe
        other = boxes(shot, (255, 0, 0) if color == (0, 0, 255) else (0, 0, 255))
        assert len(other) == 1 and other[0][1] < runs[1][0]


def read_image_srgb_of_heat_top() -> np.ndarray:
    """8-bit display value of the heat map's colour at the fail threshold and beyond."""
    from raytrace.io.compare import heat_map
    from raytrace.io.report import png_data_uri

    uri = png_data_uri(heat_map(solid(RED, 2, 2), solid(BLUE, 2, 2)))
    from io import BytesIO

    from PIL import Image

    png = Image.open(BytesIO(base64.b64decode(uri.split(",", 1)[1])))
    return np.asarray(png.convert("RGB"))[0, 0] / 255.0
