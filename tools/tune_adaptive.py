"""Where adaptive sampling's rays remove the most error: the figures behind ADAPTIVE_* in
raytrace/config.py.

    python tools/tune_adaptive.py            # about 8 minutes on 2 cores

A pixel's colour at n samples depends only on the pixel and n (camera.sample_offsets), so one
uniform render per count (1, 4, 9, ..., 64) gives every pixel's colour at every count, and the
image any rule for choosing counts would render is assembled from them exactly, without
rendering it (counts above 64, which rules give strong edges from N = 17 on, are rendered for
the pixels that get them, adaptive.render_groups, when a rule first needs them; the pixels kept
at one sample get adaptive.centre_correction from the centre pass, as the renderer does).
Scenes: the closed-form sphere of tools/bench_accuracy.py at 200x150 (truth:
analytic.truth_render) and the bunny showcase at 640x480 and 240x180 (reference: our uniform
256 spp). Prints, per scene:
- the squared error of each count in bins of the pixels' contrast (sampling.second_difference
  of the centre pass): where the centre pass's error is, and what each count buys there;
- for rules (threshold, full contrast, exponent, min side, grow; and two other contrast
  measures) around the defaults: the smallest sample count N whose image has uniform 16's RMSE,
  and the smallest whose mean FLIP is no worse than uniform 16's, each with the refinement's
  rays there as a fraction of uniform 16's (the centre pass adds 1/16 = 0.0625) and the other
  error's ratio there; and at N = 16 the RMSE and FLIP ratios. The FLIP search takes
  tools/bench_accuracy.py's adaptive counts in turn (the target takes the first of them that
  reaches it), then the smallest count in the gap below the first that does (FLIP is not
  quite monotone in N: the first crossing found by halving the gap).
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
from raytrace.camera import CameraFrame
from raytrace.framing import load_scene, scene_from_dict
from raytrace.io.compare import compare_images
from raytrace.pipeline.adaptive import (
    centre_correction,
    render_groups,
    sample_counts,
    second_difference,
)
from raytrace.pipeline.options import RenderOptions, RenderStats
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


# tools/bench_accuracy.py's adaptive counts on the bunny: its FLIP target takes the first that
# reaches uniform 16's FLIP
BENCH_COUNTS = (4, 9, 12, 14, 16, 18, 20, 25, 30, 36, 42, 49, 64)
MAX_N = 64


class Images:
    """Every pixel's colour at every count k * k: uniform renders at COUNTS, higher counts
    rendered for the pixels that need them (adaptive.render_groups) the first time they do."""

    def __init__(self, scene, prep, ref, options):
        self.prep, self.options, self.ref = prep, options, ref
        self.frame = CameraFrame.from_camera(scene.camera, scene.image.width, scene.image.height)
        self.image = {n: render(scene.with_image(samples=n), options=options, prepared=prep)
                      for n in COUNTS}
        self.se = {n: self._se(self.image[n]) for n in COUNTS}
        # a pixel kept at one sample: the centre pass with adaptive.centre_correction (from
        # its neighbours' centre samples, whatever their counts) when the renderer applies it
        self.base = (centre_correction(self.image[1], np.ones(ref.shape[:2], np.int32))
                     if config.ADAPTIVE_CENTRE_CORRECTION else self.image[1])
        self.se_base = self._se(self.base)
        self.have = {}
        self.rendered = 0                 # rays of the counts above 64
        self.ref32 = ref.astype(np.float32)
        self.budget = self.se[16].sum()   # uniform 16's squared error
        self.flip16 = compare_images(self.ref32, self.image[16]).flip

    def rmse(self, counts):
        """RMSE of the image ``counts`` would render / uniform 16's."""
        return np.sqrt(self.squared_error(counts) / self.budget)

    def flip(self, counts):
        """Mean FLIP of the image ``counts`` would render / uniform 16's."""
        return compare_images(self.ref32, self.assemble(counts)).flip / self.flip16

    def _se(self, image):
        return ((image[..., :3] - self.ref) ** 2).sum(axis=-1)

    def ensure(self, counts):
        """Render the pixels of ``counts`` above COUNTS[-1] not yet rendered at their count."""
        for n in np.unique(counts[counts > COUNTS[-1]]).tolist():
            if n not in self.have:
                self.image[n] = self.image[COUNTS[-1]].copy()
                self.have[n] = np.zeros(counts.shape, np.bool_)
            need = (counts == n) & ~self.have[n]
            if need.any():
                pixels = np.flatnonzero(need).astype(np.int64)
                flat = self.image[n].reshape(-1, self.image[n].shape[-1])
                render_groups(self.prep, self.frame, [(pixels, n)], self.options,
                              RenderStats(), flat)
                self.have[n] |= need
                self.se[n] = self._se(self.image[n])
                self.rendered += pixels.size * n

    def assemble(self, counts):
        self.ensure(counts)
        out = self.base.copy()
        for n in np.unique(counts).tolist():
            if n > 1:
                m = counts == n
                out[m] = self.image[n][m]
        return out

    def squared_error(self, counts):
        """Total squared error of the image ``counts`` would render."""
        self.ensure(counts)
        return sum((self.se_base if n == 1 else self.se[n])[counts == n].sum()
                   for n in np.unique(counts).tolist())


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    benchmarks.add_report_option(ap, "tune-adaptive")
    args = ap.parse_args(argv)
    with benchmarks.recording("tune-adaptive", "Adaptive sampling's rule", args.report,
                                enabled=not args.no_report):
        return measure()


def luminance_difference(image):
    """second_difference of the Rec. 709 luminance alone (one channel, repeated)."""
    y = image[..., :3].astype(np.float32) @ np.array([0.2126, 0.7152, 0.0722], np.float32)
    return second_difference(np.repeat(y[..., None], 3, axis=-1))


def neighbourhood_range(image):
    """The largest max - min over a pixel's 3 x 3 neighbourhood and the channels, display
    encoded as second_difference: a step also on the pixels beside an edge, and gradients."""
    v = np.clip(image[..., :3], 0.0, 1.0) ** (1 / 2.2)
    h, w = v.shape[:2]
    pad = np.pad(v, ((1, 1), (1, 1), (0, 0)), mode="edge")
    nb = np.stack([pad[dy:dy + h, dx:dx + w] for dy in range(3) for dx in range(3)])
    return (nb.max(axis=0) - nb.min(axis=0)).max(axis=-1)


def rules():
    """(label, contrast measure or None for second_difference, sample_counts keywords)."""
    return ([("default", None, {})]
            + [(f"threshold {t}/255", None, {"threshold": t / 255}) for t in (4, 6, 12, 16, 24, 32)]
            + [(f"full {f}/255", None, {"full": f / 255}) for f in (64, 128)]
            + [(f"exponent {e}", None, {"exponent": e}) for e in (0.0, 0.3, 0.5, 0.6)]
            + [(f"min side {m}", None, {"min_side": m}) for m in (1, 2)]
            + [("grow 1", None, {"grow": 1})]
            + [(f"luminance {t}/255", luminance_difference, {"threshold": t / 255})
               for t in (4, 8)]
            + [(f"3x3 range {t}/255", neighbourhood_range, {"threshold": t / 255})
               for t in (12, 24)])


def measure() -> int:
    t0 = time.perf_counter()
    for name, scene, kind in scenes():
        prep = prepare(scene)
        options = RenderOptions(threads=THREADS)
        if kind == "truth":
            ref = truth_render(scene, threads=THREADS)
        else:
            ref = render(scene.with_image(samples=256), options=options,
                         prepared=prep).astype(np.float64)
        ims = Images(scene, prep, ref, options)
        se, images, pixels = ims.se, ims.image, ref.shape[0] * ref.shape[1]
        d = second_difference(images[1])
        print(f"\n== {name} (reference: {kind}; {time.perf_counter() - t0:.0f} s)")
        print("  contrast   pixels  share of centre SE   mean SE per pixel at " +
              " ".join(f"{n:>8d}" for n in COUNTS))
        for lo, hi in itertools.pairwise(BINS):
            m = (d * 255 >= lo) & (d * 255 < hi)
            if m.any():
                print(f"  {lo:3d}-{hi:3d}  {m.mean():8.4f}  {se[1][m].sum() / se[1].sum():18.3f}   "
                      + " " * 21 +
                      " ".join(f"{se[n][m].mean():8.1e}" for n in COUNTS))
        print(f"  uniform 16: RMSE {np.sqrt(ims.budget / pixels / 3):.5f}, FLIP "
              f"{ims.flip16:.5f}; "
              "refine rays = the refinement's rays / uniform 16's")
        print(f"  {'rule':20s} {'at uniform 16 RMSE:':>19s} {'N':>3s} {'rays':>6s} {'FLIP':>6s}"
              f"   {'at its FLIP:':>12s} {'N':>3s} {'rays':>6s} {'RMSE':>6s}   at N=16: "
              f"{'RMSE':>6s} {'FLIP':>6s} {'rays':>6s}")
        for label, contrast, kw in rules():
            rule_row(ims, d if contrast is None else contrast(images[1]), label, kw)
        print(f"  (counts above 64 rendered for the pixels that needed them: "
              f"{ims.rendered / (16 * pixels):.3f} x uniform 16's rays)")
    print(f"\ndefaults: threshold {config.ADAPTIVE_CONTRAST * 255:.0f}/255, full "
          f"{config.ADAPTIVE_FULL_CONTRAST * 255:.0f}/255, exponent {config.ADAPTIVE_EXPONENT}, "
          "min side "
          f"{config.ADAPTIVE_MIN_SIDE}, grow {config.ADAPTIVE_GROW}; total "
          f"{time.perf_counter() - t0:.0f} s")
    return 0


def rule_row(ims, d, label, kw):
    """Print the rule's line: N and rays at uniform 16's RMSE and at its FLIP, and N = 16."""
    def counts(n):
        return sample_counts(d, n, **kw)

    def rays(c):
        return c[c > 1].sum() / (16 * c.size)

    at_rmse = next((n for n in range(4, MAX_N + 1) if ims.rmse(counts(n)) <= 1), None)
    at_flip = smallest(lambda n: ims.flip(counts(n)) <= 1)
    cells = []
    for n, other in ((at_rmse, ims.flip), (at_flip, ims.rmse)):
        if n is None:
            cells.append(f"{'not reached':>17s}")
        else:
            c = counts(n)
            cells.append(f"{n:3d} {rays(c):6.3f} {other(c):6.3f}")
    c16 = counts(16)
    print(f"  {label:20s} {'':19s} {cells[0]}   {'':12s} {cells[1]}   at N=16: "
          f"{ims.rmse(c16):6.3f} {ims.flip(c16):6.3f} {1 / 16 + rays(c16):6.3f}", flush=True)


def smallest(reaches):
    """The smallest N <= MAX_N for which ``reaches(N)``: the first of BENCH_COUNTS that does,
    then the first crossing in the gap below it found by halving (None: none does)."""
    lo = 3
    for n in BENCH_COUNTS:
        if reaches(n):
            hi = n
            break
        lo = n
    else:
        return None
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if reaches(mid):
            hi = mid
        else:
            lo = mid
    return hi


if __name__ == "__main__":
    sys.exit(main())
