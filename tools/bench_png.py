"""Writing a render's PNG: raytrace/io/png.py (NumPy's sRGB encoding, zlib) against the
OpenImageIO path it replaced (colorconvert to sRGB, libpng at its default zlib level), on the
showcase render, in one process, interleaved; and the levels where the two differ.

    python tools/bench_png.py [--repeats 7] [--report PATH | --no-report]

Times are medians (min-max) of in-process runs after one warm-up each, so OpenImageIO's import
and its first OCIO processor (about 0.1 s more in a new process) are not in them; file sizes
and the zlib levels' trade-off (png.py's Up filter at levels 1-6) are printed beside. Writes
docs/benchmarks/<date>-png.md (raytrace.testing.benchmarks).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from raytrace.testing import benchmarks  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    benchmarks.add_report_option(ap, "png")
    args = ap.parse_args()
    with benchmarks.recording("png", "Writing a render's PNG", args.report,
                              enabled=not args.no_report) as report:
        run(args, report)
    return 0


def showcase() -> np.ndarray:
    from raytrace.framing import load_scene
    from raytrace.pipeline.render import render

    return render(load_scene(ROOT / "scenes" / "showcase.yaml"))


def run(args, report) -> None:
    import OpenImageIO as oiio

    from raytrace.io import png
    from raytrace.io.images import _atomic_write, buffer, to_display, write_image

    image = showcase()
    tmp = Path(tempfile.mkdtemp(prefix="raytrace-png-"))
    old_path, new_path = tmp / "oiio.png", tmp / "png.png"

    def old():
        buf = buffer(np.clip(image, 0.0, None), None)
        _atomic_write(oiio.ImageBufAlgo.clamp(to_display(buf, "srgb"), 0.0, 1.0), old_path,
                      oiio.UINT8)

    def new():
        write_image(new_path, image)

    runs = {"OpenImageIO (colorconvert + libpng)": (old, old_path),
            "io/png.py (NumPy sRGB + zlib)": (new, new_path)}
    times = {name: [] for name in runs}
    for f, _ in runs.values():
        f()
    for _ in range(args.repeats):
        for name, (f, _) in runs.items():
            t = time.perf_counter()
            f()
            times[name].append(time.perf_counter() - t)
    rows = ["| writer | time (ms), median (min–max) | file bytes |", "|---|---|---|"]
    for name, (_, path) in runs.items():
        ts = [1e3 * t for t in times[name]]
        rows.append(f"| {name} | {statistics.median(ts):.1f} ({min(ts):.1f}–{max(ts):.1f}) | "
                    f"{path.stat().st_size:,} |")
    a = np.asarray(oiio.ImageBuf(str(old_path)).get_pixels(oiio.UINT8)).astype(int)
    b = np.asarray(oiio.ImageBuf(str(new_path)).get_pixels(oiio.UINT8)).astype(int)
    d = np.abs(a - b)
    rows += ["", f"{image.shape[1]}x{image.shape[0]} showcase render: the files differ by at most "
             f"{d.max()} level on {np.count_nonzero(d)} of {d.size:,} values "
             f"({np.count_nonzero(d.any(axis=-1))} pixels)."]
    levels = png.to_levels(png.srgb_encode(image))
    rows += ["", "png.py's encoding alone at zlib levels 1-6 (the same levels, Up filter):", "",
             "| zlib level | time (ms), median | bytes |", "|---|---|---|"]
    for level in range(1, 7):
        ts = []
        for _ in range(args.repeats):
            t = time.perf_counter()
            data = png.encode_png(levels, level=level)
            ts.append(1e3 * (time.perf_counter() - t))
        rows.append(f"| {level} | {statistics.median(ts):.1f} | {len(data):,} |")
    text = "\n".join(rows)
    print(text)
    report.add_section("Summary", text)


if __name__ == "__main__":
    sys.exit(main())
