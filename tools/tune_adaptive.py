"""Where adaptive sampling's rays remove the most error: the figures behind ADAPTIVE_* in
raytrace/config.py.

    python tools/tune_adaptive.py            # about 3 minutes on 2 cores

A pixel's colour at n samples depends only on the pixel and n (camera.sample_offsets), so one
uniform render per count (1, 4, 9, ..., 64) gives every pixel's colour at every count, and the
image any rule for choosing counts would render is assembled from them exactly, without
rendering it. Scenes: the closed-form sphere of tools/bench_accuracy.py at 200x150 (truth:
analytic.truth_render) and the bunny showcase at 640x480 and 240x180 (reference: our uniform
256 spp). Prints, per scene:
- the squared error of each count in bins of the pixels' contrast (sampling.second_difference
  of the centre pass): where the centre pass's error is, and what each count buys there;
- for rules (threshold, full contrast, exponent, min side, grow) around the defaults: the smallest
  sample count N whose image has uniform 16's RMSE, the refinement's rays there as a fraction of
  uniform 16's (the centre pass adds 1/16 = 0.0625), and at N = 16 the RMSE and FLIP ratios.
Ray counts, not times: refined pixels are dearer per ray than the average (tools/bench_accuracy.py
times the chosen rule). Writes the dated report docs/benchmarks/<date>-tune-adaptive.md
(raytrace/testing/benchmarks.py; --no-report: don't).
"""

from __future__ import annotations

import argparse
import itertools
import sys
import time
from pathlib import Path

import numpy as np

from raytrace import config
from raytrace.analytic import truth_render
from raytrace.framing import load_scene, scene_from_dict
from raytrace.io.compare import compare_images
from raytrace.pipeline.adaptive import sample_counts, second_difference
from raytrace.pipeline.options import RenderOptions
from raytrace.pipeline.prepare import prepare
from raytrace.pipeline.render import render
from raytrace.testing import benchmarks
from raytrace.testing.scenes import showcase_like

ROOT = Path(__file__).resolve().parent.parent
THREADS = 2                       # as tools/bench_accuracy.py: the machine's two cores

COUNTS = (1, 4, 9, 16, 25, 36, 49, 64)
BINS = (0, 1, 2, 4, 8, 16, 24, 32, 64, 128, 256)      # contrast bins, /255


def scenes():
    yield "sphere 200x150", scene_from_dict(showcase_like(200, 150, 1, 6)), "truth"
    bunny = load_scene(ROOT / "scenes" / "showcase.yaml")
    for w, h in ((640, 480), (240, 180)):
        yield f"showcase {w}x{h}", bunny.with_image(width=w, height=h), "uniform 256"


def assemble(images, counts):
    out = images[1].copy()
    for n in np.unique(counts):
        if n > 1:
            m = counts == n
            out[m] = images[int(n)][m]
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    benchmarks.add_report_option(ap, "tune-adaptive")
    args = ap.parse_args(argv)
    with benchmarks.recording("tune-adaptive", "Adaptive sampling's rule", args.report,
                                enabled=not args.no_report):
        return measure()


def measure() -> int:
    t0 = time.perf_counter()
    rules = [("default", {})] + [
        (f"threshold {t}/255", {"threshold": t / 255}) for t in (4, 16, 24, 32)] + [
        (f"full {f}/255", {"full": f / 255}) for f in (64, 128)] + [
        (f"exponent {e}", {"exponent": e}) for e in (0.0, 0.3, 0.6)] + [
        (f"min side {m}", {"min_side": m}) for m in (1, 2)] + [
        ("grow 1", {"grow": 1})]
    for name, scene, kind in scenes():
        prep = prepare(scene)
        options = RenderOptions(threads=THREADS)
        if kind == "truth":
            ref = truth_render(scene, threads=THREADS)
        else:
            ref = render(scene.with_image(samples=256), options=options,
                         prepared=prep).astype(np.float64)
        images = {n: render(scene.with_image(samples=n), options=options,
                            prepared=prep) for n in COUNTS}
        se = {n: ((images[n] - ref) ** 2).sum(axis=-1) for n in COUNTS}
        d = second_difference(images[1])
        budget = se[16].sum()
        flip16 = compare_images(ref.astype(np.float32), images[16]).flip
        print(f"\n== {name} (reference: {kind}; {time.perf_counter() - t0:.0f} s)")
        print("  contrast   pixels  share of centre SE   mean SE per pixel at " +
              " ".join(f"{n:>8d}" for n in COUNTS))
        for lo, hi in itertools.pairwise(BINS):
            m = (d * 255 >= lo) & (d * 255 < hi)
            if m.any():
                print(f"  {lo:3d}-{hi:3d}  {m.mean():8.4f}  {se[1][m].sum() / se[1].sum():18.3f}   "
                      + " " * 21 +
                      " ".join(f"{se[n][m].mean():8.1e}" for n in COUNTS))
        print(f"  {'rule':22s} {'N at uniform 16 RMSE':>20s} {'refine rays':>12s}   at N=16: "
              f"{'RMSE':>6s} {'FLIP':>6s} {'rays':>6s}")
        for label, kw in rules:
            reach = None
            for n in range(4, 65):
                c = sample_counts(d, n, **kw)
                if assemble_se(se, c) <= budget:
                    reach = (n, c[c > 1].sum() / (16 * c.size))
                    break
            c16 = sample_counts(d, 16, **kw)
            rmse = np.sqrt(assemble_se(se, c16) / budget)
            flip = compare_images(ref.astype(np.float32), assemble(images, c16)).flip / flip16
            rays = (c16.size + c16[c16 > 1].sum()) / (16 * c16.size)
            got = f"{reach[0]:>20d} {reach[1]:12.3f}" if reach else f"{'not reached':>20s} {'':12s}"
            print(f"  {label:22s} {got}   at N=16: {rmse:6.3f} {flip:6.3f} {rays:6.3f}", flush=True)
    print(f"\ndefaults: threshold {config.ADAPTIVE_CONTRAST * 255:.0f}/255, full "
          f"{config.ADAPTIVE_FULL_CONTRAST * 255:.0f}/255, exponent {config.ADAPTIVE_EXPONENT}, "
          "min side "
          f"{config.ADAPTIVE_MIN_SIDE}, grow {config.ADAPTIVE_GROW}; total "
          f"{time.perf_counter() - t0:.0f} s")
    return 0


def assemble_se(se, counts):
    """Total squared error of the image ``counts`` would render (counts above 64: 64's)."""
    total = 0.0
    for n in np.unique(counts):
        total += se[min(int(n), 64)][counts == n].sum()
    return total


if __name__ == "__main__":
    sys.exit(main())
