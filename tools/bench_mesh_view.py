"""From a mesh file to a 640x480 PNG, the whole process, against f3d.

    pip install f3d                  # F3D's Python module (VTK, offscreen rendering)
    python tools/bench_mesh_view.py [--rounds 7] [--mesh FILE ...] [--no-report]

Each side is a fresh process doing the whole job, timed from start to exit (wall clock, and the
child's CPU time): ``raytrace render MESH -o out.png`` (the default mesh scene: framed camera,
key light with shadows, fill light, ground plane; 1 sample) against a Python process that
imports f3d, creates an offscreen engine (``f3d.Engine.create(True)``), adds the mesh, renders
to an image and saves it as PNG (f3d's default scene: its own lights, no shadows); and the same
render with Numba's JIT kernel (``RAYTRACE_AOT=0``: a machine without a C compiler) instead of
the ahead-of-time one. Python's bytecode cache is on for all (PYTHONDONTWRITEBYTECODE dropped).
Warm caches: each side runs twice before the timed rounds (OS file
cache, the compiled kernels, raytrace's mesh set-up cache), then the sides alternate (A, B, C,
A, B, C, ...) and medians are reported, with the load average, and one more run's ``--stats``
(the kernel that ran; set-up stages; wall time of set-up, render and write). Meshes:
scenes/meshes/bunny.obj (69k triangles) and the bunny subdivided once (278k triangles, written
as binary PLY to a temporary folder), or those given.
"""

from __future__ import annotations

import argparse
import os
import resource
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


def timed(cmd, env=None) -> tuple[float, float]:
    """(wall seconds, CPU seconds of the child: user + system)."""
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env)
    seconds = time.perf_counter() - t
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        raise SystemExit(f"failed: {' '.join(map(str, cmd))}\n{proc.stderr}")
    if "compiling" in proc.stderr or "building" in proc.stderr:
        raise SystemExit(f"not warm: {' '.join(map(str, cmd))}\n{proc.stderr}")
    return seconds, (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument(
        "--mesh", nargs="*", help="mesh files (default: the bunny and the bunny subdivided)"
    )
    benchmarks.add_report_option(ap, "mesh-view")
    args = ap.parse_args()
    try:
        import f3d  # noqa: F401
    except ImportError:
        raise SystemExit("needs f3d: pip install f3d") from None
    import trimesh

    with (
        tempfile.TemporaryDirectory() as tmp,
        benchmarks.recording(
            "mesh-view",
            "A mesh file to a 640x480 PNG, against f3d",
            args.report,
            enabled=not args.no_report,
        ) as report,
    ):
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
        print(
            f"{args.rounds} interleaved rounds per mesh, medians; load average "
            f"{' '.join(f'{x:.2f}' for x in os.getloadavg())} at the start"
        )
        # Python's default bytecode cache for both (.pyc written at the first import, as for a
        # user; f3d's come with its wheel), even where the environment turns it off
        if os.environ.pop("PYTHONDONTWRITEBYTECODE", None):
            print(
                "PYTHONDONTWRITEBYTECODE is set here; unset for the timed processes "
                "(Python's default)"
            )
        jit_env = {**os.environ, "RAYTRACE_AOT": "0"}
        for mesh in meshes:
            n_tri = len(trimesh.load(mesh, force="mesh", process=False).faces)
            ours = [
                sys.executable,
                "-m",
                "raytrace",
                "render",
                str(mesh),
                "-o",
                str(tmp / "ours.png"),
            ]
            theirs = [sys.executable, "-c", F3D_SCRIPT, str(mesh), str(tmp / "f3d.png")]
            sides = {
                "raytrace": (ours, None),
                "f3d": (theirs, None),
                "raytrace, JIT kernel": (ours, jit_env),
            }
            for cmd, env in sides.values():  # warm: file cache, kernels, mesh cache
                timed(cmd, env), timed(cmd, env)
            wall = {k: [] for k in sides}
            cpu = {k: [] for k in sides}
            for _ in range(args.rounds):
                for k, (cmd, env) in sides.items():
                    w, c = timed(cmd, env)
                    wall[k].append(w)
                    cpu[k].append(c)
            m = {k: statistics.median(v) for k, v in wall.items()}
            mc = {k: statistics.median(v) for k, v in cpu.items()}
            print(
                f"{mesh.name} ({n_tri:,} triangles): "
                + "; ".join(
                    f"{k} {m[k]:.3f} s (runs {min(wall[k]):.3f}-{max(wall[k]):.3f}, "
                    f"CPU {mc[k]:.3f} s)"
                    for k in sides
                )
                + f": raytrace/f3d = {m['raytrace'] / m['f3d']:.2f}"
            )
            rows.append(
                (
                    mesh.name,
                    n_tri,
                    m["raytrace"],
                    m["f3d"],
                    m["raytrace, JIT kernel"],
                    mc["raytrace"],
                    mc["f3d"],
                )
            )
            stats = subprocess.run(
                ours + ["--stats"], capture_output=True, text=True
            ).stdout.splitlines()
            print(
                "  where raytrace's time goes (one more run, --stats): "
                + "; ".join(
                    line for line in stats if line.startswith(("ray path", "set-up", "wall"))
                )
            )
        print(f"load average {' '.join(f'{x:.2f}' for x in os.getloadavg())} at the end")
        table = [
            "| mesh | triangles | raytrace (s) | f3d (s) | raytrace / f3d | no slower? "
            "| raytrace, JIT kernel (s) | CPU raytrace / f3d (s) |",
            "|---|---|---|---|---|---|---|---|",
        ]
        table += [
            f"| {n} | {t:,} | {a:.3f} | {b:.3f} | {a / b:.2f} | {'yes' if a <= b else 'no'} "
            f"| {j:.3f} | {ca:.3f} / {cb:.3f} |"
            for n, t, a, b, j, ca, cb in rows
        ]
        report.add_section("Summary (medians, whole process, warm caches)", "\n".join(table))


if __name__ == "__main__":
    main()
