"""What exact spheres cost by their count: a plane and n spheres of radius 0.2 in a grid, each
exact (``exact: true``, closed form) or an icosphere, rendered whole (320x240, 1 spp, one
shadowed sun), medians of interleaved rounds of wall time.

    python tools/sphere_count.py                       # n = 1 4 16 64 256, 2 threads
    python tools/sphere_count.py --counts 8 16 32 --subdivisions 5 --threads 1

It measures config.EXACT_SPHERES_MAX (docs/configuration.md): the closed form is a loop over
the spheres per packet, an icosphere a BVH query, so past some count the icosphere wins. On a
shared machine only the ratios within one run mean anything.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from raytrace import config  # noqa: E402
from raytrace.framing import scene_from_dict  # noqa: E402
from raytrace.pipeline.options import RenderOptions  # noqa: E402
from raytrace.pipeline.prepare import prepare  # noqa: E402
from raytrace.pipeline.render import render  # noqa: E402


def scene(n: int, exact: bool, subdivisions: int):
    """A 40-wide plane and n spheres of radius 0.2 on a grid of pitch 0.5 in front of it."""
    objects = [{"shape": "plane", "center": [0, 0, 0], "normal": [0, 1, 0], "size": 40}]
    k = int(np.ceil(np.sqrt(n)))
    for i in range(n):
        x, z = (i % k - k / 2) * 0.5, (i // k - k / 2) * 0.5
        o = {"shape": "sphere", "center": [x, 0.25, z], "radius": 0.2}
        o.update({"exact": True} if exact else {"subdivisions": subdivisions})
        objects.append(o)
    return scene_from_dict({
        "camera": {"position": [0, 3, 5], "look_at": [0, 0, 0], "fov": 45},
        "image": {"width": 320, "height": 240, "samples": 1},
        "lights": [{"type": "directional", "direction": [-1, -1, -1], "shadows": True}],
        "objects": objects})


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--counts", type=int, nargs="+", default=[1, 4, 16, 64, 256])
    ap.add_argument("--subdivisions", type=int, default=config.DEFAULT_SPHERE_SUBDIVISIONS)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--rounds", type=int, default=9)
    a = ap.parse_args(argv)
    # the counts past the cap are what measures it
    config.EXACT_SPHERES_MAX = max(config.EXACT_SPHERES_MAX, *a.counts)
    options = RenderOptions(threads=a.threads)
    for n in a.counts:
        runs = []
        for exact in (True, False):
            s = scene(n, exact, a.subdivisions)
            p = prepare(s)
            for _ in range(2):
                render(s, options=options, prepared=p)
            runs.append((s, p, []))
        for _ in range(a.rounds):
            for s, p, times in runs:
                t = time.perf_counter()
                render(s, options=options, prepared=p)
                times.append(time.perf_counter() - t)
        e, i = (statistics.median(t) * 1e3 for _, _, t in runs)
        print(f"{n:4d} spheres: exact {e:7.1f} ms, icosphere({a.subdivisions}) {i:7.1f} ms, "
              f"ratio {e / i:.2f}", flush=True)


if __name__ == "__main__":
    main()
