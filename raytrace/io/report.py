"""An HTML page of failed image comparisons: reference, render and heat map side by side.

The pytest plugin (raytrace.testing) writes ``<failures folder>/index.html`` when any
``assert_image_matches`` of a run fails; ``raytrace compare REF TEST --report out.html`` writes
the same page for one pair. Per comparison the page shows, under its test id:

- the reference, the render and the heat map (raytrace.compare.heat_map) side by side, as PNG
  previews, display-encoded like a PNG of the render (clamped, sRGB; EXRs are shown that way),
  the worst 3x3 neighbourhood outlined on the heat map;
- a wipe of the render over the reference with a slider, and a button that flicks between them
  (``?show=render`` or ``?show=reference`` in the page's address sets where it starts);
- the figures: pixels over the fail threshold, the worst 3x3 mean error and where, FLIP, the
  largest error and where, mean and RMS error, PSNR, against the tolerance's limits;
- the command that accepts the render as the new reference.

The page needs no server: previews are files linked relative to the page (the plugin's, which it
writes beside the page anyway) or ``data:`` PNGs inside it (``compare --report``: one file).
Small images are enlarged by a whole factor (nearest pixel), large ones shrunk, to about
``DISPLAY_WIDTH`` CSS pixels.
"""

from __future__ import annotations

import base64
import html
import math
import os
import shlex
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping, Sequence
from urllib.parse import quote

import numpy as np

from .atomic import write_text
from .compare import Comparison

IMAGES = ("reference", "render", "diff")
DISPLAY_WIDTH = 320       # CSS pixels per image: four fit side by side on a 1400-pixel screen


@dataclass(frozen=True)
class Failure:
    """One failed comparison. ``images`` maps "reference", "render" and "diff" to a PNG file
    (linked relative to the page) or an (H, W, C) linear array (inlined as a data: PNG)."""

    test_id: str
    comparison: Comparison
    reference: str                                  # the reference file, as the test named it
    render: str = ""                                # the render's file, if it was written
    images: Mapping[str, object] = field(default_factory=dict)
    update_command: str = ""


def display_size(width: int, height: int) -> tuple[int, int]:
    """CSS size of an image preview: a whole-number enlargement up to DISPLAY_WIDTH, or a
    reduction to it."""
    scale = max(1, DISPLAY_WIDTH // width) if width <= DISPLAY_WIDTH else DISPLAY_WIDTH / width
    return max(1, round(width * scale)), max(1, round(height * scale))


def png_data_uri(pixels: np.ndarray) -> str:
    """``data:image/png;base64,...`` of a linear (H, W, C) image, display-encoded (8-bit sRGB,
    as raytrace.io.images writes PNGs)."""
    from .images import write_image

    with tempfile.TemporaryDirectory(prefix="raytrace-report-") as tmp:
        path = Path(tmp) / "preview.png"
        write_image(path, np.asarray(pixels, np.float32)[..., :3])
        data = path.read_bytes()
    return "data:image/png;base64," + base64.b64encode(data).decode("ascii")


def _src(image, page: Path) -> str:
    if isinstance(image, (str, Path)):
        rel = os.path.relpath(Path(image).resolve(), page.resolve().parent)
        return quote(Path(rel).as_posix())
    return png_data_uri(image)


def _figures(c: Comparison) -> list[tuple[str, str, float, str, bool | None]]:
    """(key, label, value, text, over the limit?) for the figure table."""
    t = c.tolerance
    nx, ny = c.neighbourhood_at
    mx, my, mc = c.max_at
    rows = [
        ("fail_pixels", f"pixels over {t.fail:g}", c.fail_pixels,
         f"{c.fail_pixels} of {c.pixels} ({c.fail_fraction_percent:.3g}%; limit "
         f"{t.fail_percent:g}%)",
         c.too_many_pixels),
        ("neighbourhood_max", "worst 3×3 mean error", c.neighbourhood_max,
         f"{c.neighbourhood_max:.3g} around (x={nx}, y={ny}) (limit {t.neighbourhood:g})",
         c.too_strong_somewhere),
        ("flip", "FLIP (mean)", c.flip, f"{c.flip:.4f}", None),
        ("max_error", "max error", c.max_error, f"{c.max_error:.3g} at (x={mx}, y={my}, {mc})",
         None),
        ("mean_error", "mean error", c.mean_error, f"{c.mean_error:.3g} (RMS {c.rms_error:.3g})",
         None),
        ("psnr", "PSNR", c.psnr, "inf" if math.isinf(c.psnr) else f"{c.psnr:.1f} dB", None),
    ]
    if c.nonfinite_pixels:
        rows.append(("nonfinite_pixels", "non-finite pixels (one image only)", c.nonfinite_pixels,
                     str(c.nonfinite_pixels), True))
    return rows


def _section(index: int, f: Failure, page: Path) -> str:
    c = f.comparison
    w, h = display_size(c.width, c.height)
    src = {k: _src(f.images[k], page) for k in IMAGES}
    e = html.escape
    size = f'width="{w}" height="{h}"'
    captions = {
        "reference": f"reference<br><code>{e(f.reference)}</code>",
        "render": "render" + (f"<br><code>{e(f.render)}</code>" if f.render else ""),
        "diff": f"heat map: black equal, pale yellow ≥ {c.tolerance.fail:g} "
                f"({e(c.tolerance.space)} values); cyan box: the worst 3×3 mean error",
    }
    # the worst 3x3 neighbourhood, outlined on the heat map
    sx, sy = w / c.width, h / c.height
    nx, ny = c.neighbourhood_at
    marker = ('<div class="marker" title="worst 3×3 mean error" '
              f'style="left:{(nx - 1) * sx - 2:.1f}px;'
              f'top:{(ny - 1) * sy - 2:.1f}px;width:{3 * sx:.1f}px;height:{3 * sy:.1f}px"></div>')
    figures = "".join(
        f'<figure class="{k}"><div class="frame"><img data-role="{k}" src="{src[k]}" {size} '
        f'alt="{k}">'
        f'{marker if k == "diff" else ""}</div><figcaption>{captions[k]}</figcaption></figure>'
        for k in IMAGES)
    wipe = (f'<figure class="flick"><div class="wipe" style="width:{w}px;height:{h}px">'
            f'<img class="under" src="{src["reference"]}" {size} alt="reference (wipe)">'
            f'<img class="over" src="{src["render"]}" {size} alt="render (wipe)" '
            f'style="clip-path:inset(0 50% 0 0)"></div>'
            f'<figcaption><input type="range" min="0" max="100" value="50" aria-label="wipe"> '
            f'<button type="button">flick</button><br>render left of the line, reference right; '
            f'<span class="showing">both</span></figcaption></figure>')
    rows = "".join(
        f'<tr data-figure="{key}" data-value="{value!r}"{" class=over" if over else ""}>'
        f"<th>{e(label)}</th><td>{e(text)}</td></tr>"
        for key, label, value, text, over in _figures(c))
    command = (f'<p>If the change is intended, accept the render as the reference:</p>'
               f'<pre class="command">{e(f.update_command)}</pre>') if f.update_command else ""
    return (f'<section class="failure" id="failure-{index}" data-test-id="{e(f.test_id)}">'
            f"<h2>{e(f.test_id)}</h2><p class=\"verdict\">{e(c.summary())}</p>"
            f'<div class="row">{figures}{wipe}</div>'
            f'<table class="figures">{rows}</table>{command}</section>\n')


_STYLE = """
body { font: 14px/1.4 system-ui, sans-serif; margin: 16px; color: #111; background: #fff; }
h1 { font-size: 20px; } h2 { font-size: 16px; font-family: monospace; margin: 8px 0 4px; }
section { border-top: 1px solid #bbb; padding: 4px 0 16px; }
.row { display: flex; gap: 12px; align-items: flex-start; }
figure { margin: 0; }
figcaption { font-size: 12px; color: #444; max-width: 320px; overflow-wrap: anywhere; }
img { display: block; image-rendering: pixelated; background: #000; }
.wipe { position: relative; } .wipe img { position: absolute; left: 0; top: 0; }
.frame { position: relative; overflow: hidden; }
.marker { position: absolute; border: 2px solid #00ffff; pointer-events: none; }
table.figures { border-collapse: collapse; margin-top: 8px; }
table.figures th { text-align: left; font-weight: normal; color: #444; padding: 1px 12px 1px 0; }
tr.over td { color: #b00000; font-weight: bold; }
pre.command { background: #f2f2f2; padding: 6px 8px; white-space: pre-wrap; }
.verdict { font-family: monospace; font-size: 12px; }
"""

_SCRIPT = """
(function () {
  var start = new URLSearchParams(location.search).get('show');
  document.querySelectorAll('figure.flick').forEach(function (fig) {
    var over = fig.querySelector('img.over'), range = fig.querySelector('input'),
        button = fig.querySelector('button'), label = fig.querySelector('.showing');
    function set(v) {
      range.value = v;
      over.style.clipPath = 'inset(0 ' + (100 - v) + '% 0 0)';
      label.textContent = v >= 100 ? 'showing the render'
                        : v <= 0 ? 'showing the reference' : 'both';
    }
    range.addEventListener('input', function () { set(Number(range.value)); });
    button.addEventListener('click', function () { set(Number(range.value) >= 100 ? 0 : 100); });
    if (start === 'render') set(100); else if (start === 'reference') set(0);
  });
})();
"""


def page(failures: Sequence[Failure], path: str | Path, title: str) -> str:
    """The HTML text of the page that will live at ``path`` (file links are relative to it)."""
    path = Path(path)
    e = html.escape
    nav = "".join(f'<li><a href="#failure-{i}">{e(f.test_id)}</a></li>'
                  for i, f in enumerate(failures))
    body = "".join(_section(i, f, path) for i, f in enumerate(failures))
    return (f'<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
            f"<title>raytrace: {e(title)}</title><style>{_STYLE}</style></head><body>\n"
            f"<h1>raytrace: {e(title)}</h1><ul class=\"index\">{nav}</ul>\n{body}"
            f"<script>{_SCRIPT}</script></body></html>\n")


def write_report(path: str | Path, failures: Sequence[Failure], title: str) -> None:
    """Write the page atomically (raytrace/atomic.py)."""
    write_text(path, page(failures, path, title))


def pair_report(path: str | Path, reference: str, test: str, comparison: Comparison,
                ref_pixels: np.ndarray, test_pixels: np.ndarray) -> None:
    """``raytrace compare REF TEST --report path``: the page for one pair, images inlined."""
    from .compare import heat_map

    same_format = Path(reference).suffix.lower() == Path(test).suffix.lower()
    failure = Failure(
        test_id=f"{test} against {reference}", comparison=comparison, reference=reference,
        render=test, images={"reference": ref_pixels, "render": test_pixels,
                "diff": heat_map(ref_pixels, test_pixels, comparison.tolerance)},
        update_command=(f"cp {shlex.quote(test)} {shlex.quote(reference)}" if same_format else ""))
    verdict = "images match" if comparison.passed else "images differ"
    write_report(path, [failure], title=f"{verdict} ({comparison.verdict})")
