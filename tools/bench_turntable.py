"""Benchmark: a turntable of N frames from one prepared scene vs N single renders, each with
its own set-up (mesh loading, normals, Embree build), measured in one run.

    python tools/bench_turntable.py [--scene scenes/showcase.yaml] [--frames 8] [--width 160]

Prints, as medians over --repeats (the two ways interleaved so load drifts hit both): the
shared set-up, the turntable's total, the N single renders' total, and how the difference
compares with the (N - 1) set-ups the turntable saves. Timings on a shared machine are
noisy: read the ratios, and the load average printed with them. Writes the dated report
docs/benchmarks/<date>-turntable.md (raytrace/testing/benchmarks.py; --no-report: don't).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

import raytrace
from raytrace.pipeline.options import RenderOptions
from raytrace.pipeline.prepare import prepare
from raytrace.pipeline.render import render
from raytrace.testing import benchmarks
from raytrace.turntables import orbit as tt

ROOT = Path(__file__).resolve().parent.parent


def shared(scene, settings, options):
    """One set-up, then every frame: (total seconds, set-up seconds)."""
    t0 = time.perf_counter()
    prepared = prepare(scene)
    t1 = time.perf_counter()
    for i in range(settings.frames):
        tt.render_frame(prepared, i, settings, options)
    return time.perf_counter() - t0, t1 - t0


def singles(scene, settings, options):
    """Each frame as its own render: (total seconds, median set-up seconds)."""
    setups = []
    t0 = time.perf_counter()
    for i in range(settings.frames):
        _, view = tt.frame_scene(scene, i, settings)
        s = time.perf_counter()
        prepared = prepare(view)
        setups.append(time.perf_counter() - s)
        render(view, options=options, prepared=prepared)
    return time.perf_counter() - t0, statistics.median(setups)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scene", default=str(ROOT / "scenes" / "showcase.yaml"))
    p.add_argument("--frames", type=int, default=8)
    p.add_argument("--width", type=int, default=160)
    p.add_argument("--height", type=int, default=120)
    p.add_argument("--samples", type=int, default=1)
    p.add_argument("--threads", type=int, default=None)
    p.add_argument("--repeats", type=int, default=3)
    benchmarks.add_report_option(p, "turntable")
    args = p.parse_args(argv)
    with benchmarks.recording("turntable", "Turntable set-up sharing", args.report,
                                enabled=not args.no_report):
        return measure(args)


def measure(args) -> int:

    scene = raytrace.load_scene(args.scene).with_image(width=args.width, height=args.height,
                                                       samples=args.samples)
    settings = tt.settings_from_scene(scene, frames=args.frames)
    options = RenderOptions(threads=args.threads)
    render(scene, options=options)   # warm-up: imports, caches, thread pool start-up

    load_before = os.getloadavg()
    rows = {"shared": [], "shared_setup": [], "singles": [], "single_setup": []}
    for r in range(args.repeats):
        order = (shared, singles) if r % 2 == 0 else (singles, shared)
        for fn in order:
            total, setup = fn(scene, settings, options)
            rows[fn.__name__].append(total)
            rows["shared_setup" if fn is shared else "single_setup"].append(setup)
    load_after = os.getloadavg()

    med = {k: statistics.median(v) for k, v in rows.items()}
    n = settings.frames
    saved = med["singles"] - med["shared"]
    setup = med["single_setup"]
    print(f"scene {args.scene}: {args.width}x{args.height}, {args.samples} spp, {n} frames, "
          f"threads {args.threads or os.cpu_count()}, medians of {args.repeats} repeats")
    print(f"load average (1, 5, 15 min): before {load_before[0]:.2f} {load_before[1]:.2f} "
          f"{load_before[2]:.2f}, after {load_after[0]:.2f} {load_after[1]:.2f} "
          f"{load_after[2]:.2f}")
    print(f"set-up (prepare) per scene:   {setup:8.3f} s  (turntable's own: "
          f"{med['shared_setup']:.3f} s)")
    print(f"turntable, {n} frames:        {med['shared']:8.3f} s  ({med['shared'] / n:.3f} s per "
          "frame)")
    print(f"{n} single renders + set-ups: {med['singles']:8.3f} s  ({med['singles'] / n:.3f} s per "
          "frame)")
    print(f"saved by sharing:            {saved:8.3f} s  vs (N - 1) x set-up = "
          f"{(n - 1) * setup:.3f} s "
          f"(ratio {saved / ((n - 1) * setup):.2f})")
    print(f"singles / turntable:         {med['singles'] / med['shared']:8.2f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
