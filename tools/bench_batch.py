"""Speed-up of a batch on a local Dask cluster (2 worker processes, 1 thread each) against the
same batch in-process (all cores in one process, and one thread), measured in one run.

    python tools/bench_batch.py [--frames 8] [--width 640] [--height 480] [--repeats 3]

The batch: a turntable of the showcase (bunny, 69k triangles) and one of scenes/turntable.yaml
(the teapot), ``--frames`` each, written as PNGs to a temporary folder. Every repeat starts
with empty scene caches (in this process and on the workers), so each includes the scenes'
set-up as a real batch does. The three ways run interleaved, repeat by repeat, so load from
other processes falls on all of them alike; medians are printed with the load average.
Cluster start-up is timed on its own: it is paid once per `--workers` run, not per batch.
Writes the dated report docs/benchmarks/<date>-batch.md (raytrace/testing/benchmarks.py;
--no-report: don't).
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

from raytrace.distributed import cluster as dask_cluster
from raytrace.distributed import jobs as batch_jobs
from raytrace.distributed import runner
from raytrace.pipeline.options import RenderOptions
from raytrace.testing import benchmarks

ROOT = Path(__file__).resolve().parent.parent


def _clear_cache():
    from raytrace.distributed import tasks

    tasks._CACHE.clear()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=8, help="frames per turntable")
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--height", type=int, default=480)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--workers", type=int, default=2)
    benchmarks.add_report_option(ap, "batch")
    args = ap.parse_args()
    with benchmarks.recording("batch", "Batches on a local Dask cluster", args.report,
                                enabled=not args.no_report):
        return measure(args)


def measure(args) -> int:

    from distributed import Client, LocalCluster

    work = Path(tempfile.mkdtemp(prefix="bench_batch."))
    jobs_file = work / "jobs.yaml"
    jobs_file.write_text(json.dumps({"jobs": [
        {"scene": str(ROOT / "scenes" / "showcase.yaml"), "turntable": {"frames": args.frames}},
        {"scene": str(ROOT / "scenes" / "turntable.yaml"), "turntable": {"frames": args.frames}},
    ]}))
    jobs = batch_jobs.load_jobs(jobs_file)
    image = {"width": args.width, "height": args.height}
    n_frames = 2 * args.frames
    print(f"batch: 2 turntables x {args.frames} frames at {args.width}x{args.height} "
          f"({n_frames} frames), {os.cpu_count()} cores; load average before: "
          f"{' '.join(f'{x:.2f}' for x in os.getloadavg())}")

    t0 = time.perf_counter()
    # as `raytrace batch --workers N` starts them
    fast_malloc = dask_cluster._fast_malloc_on_workers()
    fast_malloc.__enter__()
    cluster = LocalCluster(n_workers=args.workers, threads_per_worker=1, processes=True,
                           host="127.0.0.1", dashboard_address=None, silence_logs=logging.ERROR)
    client = Client(cluster)
    # workers import the renderer once
    client.run(lambda: bool(__import__("raytrace.distributed.tasks")))
    startup = time.perf_counter() - t0

    ways = {
        "in-process, every core": dict(client=None, options=RenderOptions()),
        "in-process, 1 thread": dict(client=None, options=RenderOptions(threads=1)),
        f"LocalCluster, {args.workers} workers x 1 thread": dict(client=client, options=None),
    }
    times: dict[str, list[float]] = {k: [] for k in ways}
    try:
        for r in range(args.repeats):
            for name, kw in ways.items():
                _clear_cache()
                client.run(_clear_cache)
                out = work / f"out-{r}-{len(times[name])}-{abs(hash(name))}"
                t = time.perf_counter()
                result = runner.run_batch(jobs, out, image=image, **kw)
                times[name].append(time.perf_counter() - t)
                if result.failed or result.frames != n_frames:
                    print(f"{name}: failed: {[j.error for j in result.failed]}")
                    return 1
    finally:
        client.close()
        cluster.close()

    med = {k: statistics.median(v) for k, v in times.items()}
    base, single, dist = med.values()
    for name, v in times.items():
        print(f"{name:34s} median {med[name]:6.2f} s  ({n_frames / med[name]:5.2f} frames/s)  "
              f"runs: {', '.join(f'{x:.2f}' for x in v)}")
    print(f"cluster start-up (once): {startup:.2f} s")
    print(f"speed-up of the cluster: {base / dist:.2f}x against in-process on every core, "
          f"{single / dist:.2f}x against in-process on 1 thread")
    print(f"load average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
