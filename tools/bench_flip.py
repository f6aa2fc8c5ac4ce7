"""FLIP of a 640x480 pair as ``raytrace compare`` computes it (io/compare.py's _MeanFlip:
flip.FlipRows on two 8-bit sRGB images decoded by table), the code before against now.

    python tools/bench_flip.py [--before COMMIT] [--rounds N] [--report PATH | --no-report]

Each round runs, in turn (interleaved), a fresh process per variant and thread count (1: the
caller's thread alone; 2: FlipRows' own helper thread too), which times its first FlipRows (as
compare pays it: new buffers, first products) and then the best of ``--warm`` more, CPU
(process_time, both threads) and wall. The pair is tools/bench_startup.py's: a gradient and the
same with N(0, 0.002) noise, both written as 8-bit PNG codes. Prints medians and the ratios
now / before, checks that both maps agree within tests/test_flip.py's tolerance, and writes a
dated report under docs/benchmarks/.
"""

from __future__ import annotations

import argparse
import datetime
import importlib.util
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
BEFORE = "a555058"          # main before this work: flip.py of 552924a (banded products)


def pair(kind: str = "noise"):
    """Two (480, 640, 3) uint8 sRGB images: ``noise``, tools/bench_startup.py's two PNGs (a
    gradient, and it with N(0, 0.002) noise: every pixel may differ); ``local``, the gradient
    and it with a 40 x 40 patch recoloured at rows 200-239 (a regression that changes one
    object: the rows out of the filters' reach of the patch are skipped)."""
    import numpy as np

    from raytrace.io import srgb

    rng = np.random.default_rng(1)
    y, x = np.mgrid[0:480, 0:640] / np.array([480.0, 640.0])[:, None, None]
    a = np.stack([x, y, 0.5 * (x + y)], axis=-1).astype(np.float32)
    b = np.clip(a + rng.normal(0, 0.002, a.shape), 0, 1).astype(np.float32)
    if kind == "local":
        b = a.copy()
        b[200:240, 300:340] = (0.8, 0.3, 0.2)

    def codes(img):
        return np.round(srgb.encode(np.clip(img, 0, 1)) * 255).astype(np.uint8)

    return codes(a), codes(b)


def child(module_path: str, threads: int, warm: int, kind: str, save: str | None) -> None:
    import numpy as np

    from raytrace.io import srgb

    spec = importlib.util.spec_from_file_location("raytrace.io._flip_bench", module_path)
    flip = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(flip)
    if threads == 1:
        class _NoHelper:                    # FlipRows' helper thread never takes a band
            def __init__(self, fn, *args):
                pass

            def result(self):
                pass

            def join(self):
                pass

        flip.Background = _NoHelper
    a, b = pair(kind)
    table = srgb.decode_table(8)

    def source(codes):                      # images.StoredImage.linear_rows
        def fill(y0, y1, out):
            np.take(table, codes[y0:y1, :, :3].transpose(2, 0, 1), out=out, mode="clip")
        return codes.shape[:2], fill

    runs = []
    for _ in range(1 + warm):
        t, c = time.perf_counter(), time.process_time()
        fmap = flip.FlipRows(source(a), source(b)).result()
        mean = float(np.mean(fmap, dtype=np.float64))
        runs.append((time.perf_counter() - t, time.process_time() - c))
    if save:
        np.save(save, fmap)
    print(json.dumps({"first_wall": runs[0][0], "first_cpu": runs[0][1],
                      "warm_wall": min(r[0] for r in runs[1:]) if warm else None,
                      "warm_cpu": min(r[1] for r in runs[1:]) if warm else None,
                      "mean": mean}))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--before", default=BEFORE, help=f"the commit to compare with ({BEFORE})")
    ap.add_argument("--rounds", type=int, default=7, help="interleaved rounds (default 7)")
    ap.add_argument("--warm", type=int, default=5, help="warm calls per process (default 5)")
    ap.add_argument("--report", type=Path, help="report path (default "
                    "docs/benchmarks/<date>-flip.md)")
    ap.add_argument("--no-report", action="store_true", help="print only")
    ap.add_argument("--child", nargs=4, help=argparse.SUPPRESS)
    ap.add_argument("--save", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        child(args.child[0], int(args.child[1]), int(args.child[2]), args.child[3], args.save)
        return 0

    tmp = Path(tempfile.mkdtemp(prefix="bench_flip_"))
    before = tmp / "flip_before.py"
    before.write_text(subprocess.run(["git", "-C", str(ROOT), "show",
                                      f"{args.before}:raytrace/io/flip.py"],
                                     check=True, capture_output=True, text=True).stdout)
    variants = {"before": before, "now": ROOT / "raytrace" / "io" / "flip.py"}
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")      # as compare imports NumPy
    env.pop("PYTHONDONTWRITEBYTECODE", None)

    def run(name, threads, kind, save=None):
        cmd = [sys.executable, __file__, "--child", str(variants[name]), str(threads),
               str(args.warm), kind] + (["--save", str(save)] if save else [])
        out = subprocess.run(cmd, check=True, capture_output=True, text=True, env=env,
                             cwd=ROOT).stdout
        return json.loads(out.strip().splitlines()[-1])

    # the maps: now against before (tests/test_flip.py holds both to NVIDIA's within 1e-4)
    import numpy as np

    kinds = ("noise", "local")
    agree = {}
    for kind in kinds:
        for name in variants:
            run(name, 2, kind, save=tmp / f"{name}-{kind}.npy")
        m_before, m_now = np.load(tmp / f"before-{kind}.npy"), np.load(tmp / f"now-{kind}.npy")
        agree[kind] = (float(np.abs(m_now - m_before).max()),
                       abs(float(m_now.mean(dtype=np.float64))
                           / float(m_before.mean(dtype=np.float64)) - 1.0))

    load = [os.getloadavg()[0]]
    results = {(n, t, k): [] for n in variants for t in (1, 2) for k in kinds}
    for i in range(args.rounds):
        for kind in kinds:
            for t in (1, 2):
                for n in variants:
                    results[n, t, kind].append(run(n, t, kind))
        load.append(os.getloadavg()[0])
        print(f"round {i + 1}/{args.rounds} done (load {load[-1]:.2f})", flush=True)

    def med(n, t, key, kind):
        return statistics.median(r[key] for r in results[n, t, kind])

    commit = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"],
                            capture_output=True, text=True).stdout.strip()
    dirty = subprocess.run(["git", "-C", str(ROOT), "status", "--porcelain", "--",
                            "raytrace"], capture_output=True, text=True).stdout.strip()
    lines = [
        f"# FLIP of a 640x480 pair: now against {args.before}",
        "",
        f"{datetime.date.today().isoformat()}, commit {commit}"
        f"{' (raytrace/ with uncommitted changes)' if dirty else ''}; "
        f"`python tools/bench_flip.py --rounds {args.rounds} --warm {args.warm}`; "
        f"load average {min(load):.2f}-{max(load):.2f} (`os.getloadavg`, 1 min) on this "
        f"{os.cpu_count()}-core machine. Medians of {args.rounds} interleaved rounds, each "
        "a fresh process per line (OPENBLAS_NUM_THREADS=1, as compare imports NumPy): its "
        f"first FlipRows (what `raytrace compare` pays) and the best of {args.warm} more. "
        "CPU is both threads' (process_time).",
        "",
        "Maps: now against before, at most "
        + ", ".join(f"{agree[k][0]:.2e} per pixel and {agree[k][1]:.1e} in the mean (relative) "
                    f"on `{k}`" for k in kinds)
        + "; both are held to NVIDIA's flip-evaluator within 1e-4 per pixel and 0.1 % in the "
        "mean by tests/test_flip.py.",
        "",
        "Pairs (480 x 640): `noise`, tools/bench_startup.py's (a gradient and it with N(0, 0.002) "
        "noise, every row differs: what `bench_startup --only compare` times); `local`, the "
        "gradient and it with a 40 x 40 patch recoloured (rows 200-239): the bands out of the "
        "filters' reach (10 rows) of the patch are skipped as identical.",
        "",
        "| pair | threads | | first call CPU ms | wall ms | warm CPU ms | wall ms |",
        "|---|---|---|---|---|---|---|",
    ]
    keys = ("first_cpu", "first_wall", "warm_cpu", "warm_wall")
    for kind in kinds:
        for t in (1, 2):
            for n in variants:
                lines.append(f"| {kind} | {t} | {n} | "
                             + " | ".join(f"{med(n, t, k, kind) * 1e3:.1f}" for k in keys) + " |")
            lines.append(f"| {kind} | {t} | now / before | " + " | ".join(
                f"{med('now', t, k, kind) / med('before', t, k, kind):.2f}x" for k in keys) + " |")
            rounds = list(zip(results["now", t, kind], results["before", t, kind], strict=True))
            paired = [statistics.median(n[k] / b[k] for n, b in rounds) for k in keys]
            lines.append(f"| {kind} | {t} | per-round ratio, median | "
                         + " | ".join(f"{x:.2f}x" for x in paired) + " |")
    lines += ["", "Ratios: of the medians, and the median of each round's now / before (the "
              "two ran seconds apart: less of the host's drift). Target (issue 14's compare): "
              "FLIP at <= 0.5x the CPU time before, and the wall time compare waits for it cut "
              "accordingly."]
    text = "\n".join(lines) + "\n"
    print(text)
    if not args.no_report:
        path = args.report or ROOT / "docs" / "benchmarks" / (
            f"{datetime.date.today().isoformat()}-flip.md")
        path.write_text(text)
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
