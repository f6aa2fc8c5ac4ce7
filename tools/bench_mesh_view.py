"""From a mesh file to a 640x480 PNG, the whole process, against f3d.

    pip install f3d                  # F3D's Python module (VTK, offscreen rendering)
    python tools/bench_mesh_view.py [--rounds 7] [--mesh FILE ...] [--no-report]

Each side is a fresh process doing the whole job, timed from start to exit (wall clock):
``raytrace render MESH -o out.png`` (the default mesh scene: framed camera, key light with
shadows, fill light, ground plane; 1 sample) against a Python process that imports f3d,
creates an offscreen engine (``f3d.Engine.create(True)``), adds the mesh, renders to an image
and saves it as PNG (f3d's default scene: its own lights, no shadows). Warm caches: each side
runs once before the timed rounds (OS file cache, Numba's compiled kernels, raytrace's mesh
set-up cache), then the sides alternate (A, B, A, B, ...) and medians are reported, with the
load average, and one more run's ``--stats`` (set-up stages; wall time of set-up, render and
write; the render's includes loading the compiled kernels). Meshes: scenes/meshes/bunny.obj (69k
triangles) and the bunny subdivided once
(278k triangles, written as binary PLY to a temporary folder), or those given.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from raytrace.testing import benchmarks

ROOT = Path(__file__).resolve().parent.parent

F3D_SCRIPT = """
import sys, f3d
engine = f3d.Engine.create(True)
engine.window.size = (640, 480)
engine.scene.add(sys.argv[1])
engine.window.render_to_image().save(sys.argv[2])
"""


def timed(cmd) -> float:
    t = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True)
    seconds = time.perf_counter() - t
    if proc.returncode != 0:
        raise SystemExit(f"failed: {' '.join(map(str, cmd))}\n{proc.stderr}")
    return seconds


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--mesh", nargs="*",
                    help="mesh files (default: the bunny and the bunny subdivided)")
    benchmarks.add_report_option(ap, "mesh-view")
    args = ap.parse_args()
    try:
        import f3d  # noqa: F401
    except ImportError:
        raise SystemExit("needs f3d: pip install f3d") from None
    import trimesh

    with tempfile.TemporaryDirectory() as tmp, benchmarks.recording(
            "mesh-view", "A mesh file to a 640x480 PNG, against f3d", args.report,
            enabled=not args.no_report) as report:
        tmp = Path(tmp)
        meshes = [Path(m) for m in args.mesh] if args.mesh else None
        if meshes is None:
            bunny = ROOT / "scenes" / "meshes" / "bunny.obj"
            dense = tmp / "bunny-subdivided.ply"
            m = trimesh.load(bunny, process=False)
            v, f = trimesh.remesh.subdivide(m.vertices, m.faces)
            trimesh.Trimesh(v, f, process=False).export(dense)
            meshes = [bunny, dense]
        rows = []
        print(f"{args.rounds} interleaved rounds per mesh, medians; load average "
              f"{' '.join(f'{x:.2f}' for x in os.getloadavg())} at the start")
        for mesh in meshes:
            n_tri = len(trimesh.load(mesh, force="mesh", process=False).faces)
            ours = [sys.executable, "-m", "raytrace", "render", str(mesh), "-o",
                    str(tmp / "ours.png")]
            theirs = [sys.executable, "-c", F3D_SCRIPT, str(mesh), str(tmp / "f3d.png")]
            timed(ours), timed(theirs), timed(ours)          # warm: file cache, kernels, mesh cache
            a, b = [], []
            for _ in range(args.rounds):
                a.append(timed(ours))
                b.append(timed(theirs))
            ma, mb = statistics.median(a), statistics.median(b)
            print(f"{mesh.name} ({n_tri:,} triangles): raytrace {ma:.3f} s (runs "
                  f"{min(a):.3f}-{max(a):.3f}), "
                  f"f3d {mb:.3f} s ({min(b):.3f}-{max(b):.3f}): raytrace/f3d = {ma / mb:.2f}")
            rows.append((mesh.name, n_tri, ma, mb))
            stats = subprocess.run(ours + ["--stats"], capture_output=True,
                                   text=True).stdout.splitlines()
            print("  where raytrace's time goes (one more run, --stats): "
                  + "; ".join(line for line in stats if line.startswith(("set-up", "wall"))))
        print(f"load average {' '.join(f'{x:.2f}' for x in os.getloadavg())} at the end")
        table = ["| mesh | triangles | raytrace (s) | f3d (s) | raytrace / f3d | no slower? |",
                 "|---|---|---|---|---|---|"]
        table += [f"| {n} | {t:,} | {a:.3f} | {b:.3f} | {a / b:.2f} | {'yes' if a <= b else 'no'} |"
                  for n, t, a, b in rows]
        report.add_section("Summary (medians, whole process, warm caches)", "\n".join(table))


if __name__ == "__main__":
    main()
