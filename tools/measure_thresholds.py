"""Measure what the comparison thresholds must separate: for every scene in scenes/, at the
reference size, the differences between renders that must match (run to run, 1 vs 2 threads,
float32 vs the half-float reference file) and renders that must not (the perturbations of
raytrace.testing: key light turned 2 degrees, exponents x0.75, normal mode switched).

    python tools/measure_thresholds.py [scene.yaml ...] [--no-report]

Prints, per pair: the percentage of pixels whose largest channel difference exceeds each
candidate pixel threshold (display values: clamped, sRGB-encoded), the max and mean error,
OSPRay's worst 3x3 mean error, and FLIP; then, over all scenes, the range of each kind of pair
(the table docs/regression-testing.md links to). Writes the dated report
docs/benchmarks/<date>-thresholds.md (raytrace/testing/benchmarks.py). The choice in
raytrace/config.py
cites these figures.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np

from raytrace import config
from raytrace.framing import load_scene
from raytrace.io.compare import Tolerance, compare_images
from raytrace.io.images import read_image, write_image
from raytrace.testing import benchmarks, perturbations, reference_scene, render_reference, stored_as

ROOT = Path(__file__).resolve().parent.parent

# Blender's render tests (idiff -fail 0.016 -failpercent 1), for comparison
BLENDER = Tolerance(fail=0.016, fail_percent=1.0, neighbourhood=float("inf"))
CANDIDATES = (0.002, 0.004, 0.008, 0.016, 0.032)


def row(label, ref, img, space="display"):
    c = compare_images(ref, img, Tolerance(space=space))
    b = compare_images(ref, img, replace(BLENDER, space=space))
    d = np.abs(np.asarray(_disp(ref, space)) - np.asarray(_disp(img, space))).max(axis=2)
    pct = "  ".join(f"{100.0 * (d > t).mean():7.3f}" for t in CANDIDATES)
    print(f"  {label:<22} {pct}   max {c.max_error:8.5f}  mean {c.mean_error:9.2e}  "
          f"3x3 {c.neighbourhood_max:9.2e}  FLIP {c.flip:.5f}  {c.verdict}  (Blender's: "
          f"{b.verdict})")
    return c, b


def _disp(img, space):
    import OpenImageIO as oiio

    from raytrace.io.compare import _in_space
    return _in_space(np.asarray(img, np.float32)[:, :, :3], space).get_pixels(oiio.FLOAT)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("scenes", nargs="*", help="scene files (default: every scene in scenes/)")
    benchmarks.add_report_option(ap, "thresholds")
    args = ap.parse_args(argv)
    with benchmarks.recording("thresholds", "Comparison thresholds", args.report,
                                enabled=not args.no_report) as report:
        kinds = measure([Path(a) for a in args.scenes] or sorted((ROOT / "scenes").glob("*.yaml")))
        report.add_section("Summary", summary(kinds))
    return 0


MUST_PASS = ("run to run", "1 vs 2 threads", "half reference", "PNG reference")
OLD_RULE = ("PNG, raw render",)   # shown for the record: the rule stored_as replaced


def summary(kinds: dict) -> str:
    """Markdown table: for each kind of pair, over the scenes, the range of the percentage of
    pixels over the fail threshold and of the worst 3x3 mean error, how many fail with config's
    limits and how many with Blender's."""
    fail, pct, hood = config.COMPARE_FAIL, config.COMPARE_FAIL_PERCENT, config.COMPARE_NEIGHBOURHOOD
    lines = [f"Over {len({s for rows in kinds.values() for s, _ in rows})} scenes at the reference "
             f"size. Limits (raytrace/config.py): a pixel fails over {fail:g}, an image over "
             f"{pct:g}% of its pixels or a worst 3x3 mean error over {hood:g}. A pair that must "
             f"pass should be far below both limits, one that must fail above at least one.", "",
             f"| pair | must | pixels over {fail:g} (%) | worst 3x3 mean | max error | fails (of "
             f"scenes) | fails with Blender's {BLENDER.fail:g} / {BLENDER.fail_percent:g}% |",
             "|---|---|---|---|---|---|---|"]
    for kind, rows in kinds.items():
        c = [r for _, (r, _) in rows]
        b = [r for _, (_, r) in rows]
        p = [r.fail_fraction_percent for r in c]
        n = [r.neighbourhood_max for r in c]
        m = [r.max_error for r in c]
        verdict = 'pass' if kind in MUST_PASS else '(old rule)' if kind in OLD_RULE else 'fail'
        lines.append(f"| {kind} | {verdict} | {min(p):.3g} – {max(p):.3g} | "
                     f"{min(n):.2g} – {max(n):.2g} | {min(m):.2g} – {max(m):.2g} | "
                     f"{sum(not r.passed for r in c)} of {len(c)} | "
                     f"{sum(not r.passed for r in b)} of {len(b)} |")
    return "\n".join(lines)


def measure(scenes) -> dict:
    """Print every scene's pairs; return {kind: [(scene name, (Comparison, Blender's
    Comparison))]}."""
    kinds: dict = {}

    def keep(kind, name, comparison):
        kinds.setdefault(kind, []).append((name, comparison))

    header = "  ".join(f">{t:<6g}" for t in CANDIDATES)
    print(f"% of pixels over each threshold (display values)\n  {'pair':<22} {header}")
    for path in scenes:
        scene = reference_scene(load_scene(path))
        print(f"{path.name} ({scene.image.width}x{scene.image.height}, {scene.image.samples} spp)")
        a = render_reference(scene, threads=2)
        b = render_reference(scene, threads=2)
        c = render_reference(scene, threads=1)
        with tempfile.TemporaryDirectory() as tmp:
            write_image(Path(tmp) / "ref.exr", a)
            half = read_image(Path(tmp) / "ref.exr")
        print(f"  run-to-run bitwise equal: {np.array_equal(a, b)}; 1 vs 2 threads bitwise equal: "
              f"{np.array_equal(a, c)}")
        keep("run to run", path.stem, row("run to run", a, b))
        keep("1 vs 2 threads", path.stem, row("1 vs 2 threads", a, c))
        keep("half reference", path.stem, row("half reference", half, a))
        with tempfile.TemporaryDirectory() as tmp:
            # an 8-bit PNG reference: the plugin compares the render as the PNG stores it
            # (raytrace.testing.stored_as); the raw render against it is the rule it replaced
            png = Path(tmp) / "ref.png"
            write_image(png, a)
            png_ref = read_image(png)
            keep("PNG reference", path.stem, row("PNG reference", png_ref, stored_as(png, a)))
            keep("PNG, raw render", path.stem, row("PNG, raw render", png_ref, a))
            for name, changed in perturbations(scene, Path(tmp) / "perturbed").items():
                if isinstance(changed, str):
                    print(f"  {name:<22} (not applicable: {changed})")
                    continue
                image = render_reference(changed, threads=2)
                keep(name, path.stem, row(name, half, image))
                keep(f"{name}, PNG reference", path.stem,
                     row(f"{name}, PNG ref", png_ref, stored_as(png, image)))
    return kinds


if __name__ == "__main__":
    sys.exit(main())
