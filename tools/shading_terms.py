"""The figure of docs/shading-model.md: each term of the shading model on the same object.

    python tools/shading_terms.py [-o docs/shading-terms.png] [--width 240] [--samples 4]

The teapot of scenes/turntable.yaml under one shadowed directional light from the right, rendered
by the renderer itself once per term, each with everything else switched off through the scene
(raytrace.testing.scenes.shading_term_scenes):

    ambient       c_r c_a                                   (no light)
    Lambert       c_r c_l V max(0, n·l)                     (c_a = 0, c_p = 0)
    two-sided     c_r c_l V (max(0, n·l) + max(0, -n·l))    (two_sided: true)
    Phong         c_p c_l V [n·l > 0] max(0, e·r)^p         (c_r = 0, highlight: phong)
    Blinn-Phong   c_p c_l V [n·l > 0] max(0, n·h)^p         (c_r = 0, highlight: blinn-phong)
    sum           ambient + Lambert + Blinn-Phong           (the material as a whole)
    Gooch         t k_warm + (1 - t) k_cool                 (model: gooch)

Panels are linear renders, sRGB-encoded for the figure with the same clamp for all. The script
checks, before writing, that the sum panel is the ambient, Lambert and Blinn-Phong panels added
(the model is linear in its terms; box filtering keeps that), and prints the largest difference.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

from raytrace.framing import scene_from_dict
from raytrace.io.atomic import atomic_output
from raytrace.io.images import write_image
from raytrace.pipeline.render import render
from raytrace.testing.scenes import (
    TERMS_AMBIENT,
    TERMS_DIFFUSE,
    TERMS_EXPONENT,
    TERMS_SPECULAR,
    shading_term_scenes,
)

ROOT = Path(__file__).resolve().parent.parent

LEGEND = (f"Utah teapot, smooth normals\none directional light from the right,\nshadow rays on\n"
          f"c_r = {TERMS_DIFFUSE}\nc_a = {TERMS_AMBIENT}, c_p = {TERMS_SPECULAR}, p = "
          f"{TERMS_EXPONENT}\nV: shadow visibility (0 or 1)\nGooch: the paper's "
          "defaults,\nsilhouette 0.2\n"
          f"made by tools/shading_terms.py")


def panels(width: int, height: int, samples: int) -> list[tuple[str, str, np.ndarray]]:
    return [(label, formula, render(scene_from_dict(d, file="tools/shading_terms.py")))
            for label, formula, d in shading_term_scenes(width, height, samples)]


def sum_error(rendered) -> float:
    """Largest |sum - (ambient + Lambert + Blinn-Phong)| over the image (linear values)."""
    by = {label: image for label, _, image in rendered}
    return float(np.abs(by["sum"] - (by["ambient"] + by["Lambert"]
                                     + by["Blinn-Phong highlight"])).max())


def figure(rendered, columns: int = 4, label_height: int = 40):
    """The labelled grid as an 8-bit RGB Pillow image (panels sRGB-encoded by image_io)."""
    from PIL import Image, ImageDraw, ImageFont

    h, w = rendered[0][2].shape[:2]
    rows = -(-len(rendered) // columns)
    gap = 6
    sheet = Image.new("RGB",
                      (columns * w + (columns - 1) * gap,
                       rows * (h + label_height) + (rows - 1) * gap),
                      (255, 255, 255))
    draw = ImageDraw.Draw(sheet)
    title, formula_font = ImageFont.load_default(size=15), ImageFont.load_default(size=12)
    with tempfile.TemporaryDirectory(prefix="shading-terms-") as tmp:
        for i, (label, formula, image) in enumerate(rendered):
            path = Path(tmp) / f"{i}.png"
            write_image(path, image)                 # clamped, sRGB-encoded like any PNG render
            x, y = (i % columns) * (w + gap), (i // columns) * (h + label_height + gap)
            with Image.open(path) as panel:
                sheet.paste(panel.convert("RGB"), (x, y))
            draw.text((x + 4, y + h + 3), label, fill=(0, 0, 0), font=title)
            draw.text((x + 4, y + h + 21), formula, fill=(60, 60, 60), font=formula_font)
        if len(rendered) % columns:              # the legend in the first free cell
            i = len(rendered)
            x, y = (i % columns) * (w + gap), (i // columns) * (h + label_height + gap)
            draw.multiline_text((x + 8, y + 8), LEGEND, fill=(40, 40, 40), font=formula_font,
                                spacing=5)
    return sheet


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-o", "--output", type=Path, default=ROOT / "docs" / "shading-terms.png")
    ap.add_argument("--width", type=int, default=240, help="panel width (height: 3/4 of it)")
    ap.add_argument("--samples", type=int, default=4)
    args = ap.parse_args(argv)
    rendered = panels(args.width, args.width * 3 // 4, args.samples)
    error = sum_error(rendered)
    print(f"sum panel vs ambient + Lambert + Blinn-Phong: max |difference| {error:.2e} (linear)")
    if error > 1e-5:
        print("shading_terms: error: the terms do not add up to the sum", file=sys.stderr)
        return 1
    with atomic_output(args.output) as tmp:
        figure(rendered).save(tmp, format="PNG", optimize=True)
    print(f"wrote {args.output} ({args.output.stat().st_size // 1024} KB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
