"""What a ray of bench_accuracy's diffuse scene costs, and where: Embree per ray on variants of
the scene, and the compiled render's CPU per pixel in bands of the image.

    python tools/ray_costs.py                     # 200x150 / 1 spp, 9 interleaved rounds
    python tools/ray_costs.py --size 200 150 4 --report docs/benchmarks/$(date +%F)-ray-costs.md

The scene is tools/bench_accuracy.py's ``diffuse`` one (a subdivision-6 icosphere, 81,920
triangles, on a 40-wide plane of 2 triangles, one shadowed sun). Its rays are recorded from a
render (tools/bench_speed.py's Recorder, tile by tile as the compiled path cuts the image) and
cast, on one thread, through Embree 4's packet queries on: the scene as rendered; the sphere
alone; the plane alone; the plane split into a k x k grid of squares (k = 4, 16, 64: the same
plane, more, smaller triangles); and, for information, the scene without Embree's robust flag
(which tests/test_embree4.py needs against leaks), and the scene with the exact sphere
(``exact: true``, in closed form beside Embree's plane) in place of the icosphere. Then the
render's own CPU time per pixel in bands of rows (above the horizon, the horizon and the sphere,
the near floor) with its stage split, and the whole frame's CPU per ray (primary and shadow)
with the icosphere and with the exact sphere, interleaved. CPU times (thread_time), medians of
interleaved rounds: on a shared machine only the ratios within one run mean anything.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tools"))


def grid_plane(mesh, k: int):
    """``mesh`` (geometry.py's plane: corners in order (-,-), (+,-), (+,+), (-,+)) as a k x k
    grid of squares, two triangles each, facing the same way."""
    c0, c1, _, c3 = mesh.vertices[:4]
    s = np.linspace(0.0, 1.0, k + 1)
    points = np.array([[c0 + (c1 - c0) * a + (c3 - c0) * b for a in s] for b in s]).reshape(-1, 3)
    faces = []
    for j in range(k):
        for i in range(k):
            p0 = j * (k + 1) + i
            faces += [[p0, p0 + 1, p0 + k + 2], [p0, p0 + k + 2, p0 + k + 1]]
    faces = np.array(faces)
    want = np.cross(mesh.vertices[mesh.faces[0, 1]] - mesh.vertices[mesh.faces[0, 0]],
                    mesh.vertices[mesh.faces[0, 2]] - mesh.vertices[mesh.faces[0, 0]])
    got = np.cross(points[faces[0, 1]] - points[faces[0, 0]],
                   points[faces[0, 2]] - points[faces[0, 0]])
    if np.dot(want, got) < 0:
        faces = faces[:, ::-1].copy()
    return dataclasses.replace(mesh, vertices=points, faces=faces)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, nargs=3, default=(200, 150, 1), metavar=("W", "H", "SPP"))
    ap.add_argument("--rounds", type=int, default=9)
    ap.add_argument("--report", type=Path)
    args = ap.parse_args(argv)
    load = os.getloadavg()
    from bench_accuracy import sphere_scene
    from bench_speed import cast_calls, record_rays

    from raytrace import geometry
    from raytrace.camera import CameraFrame
    from raytrace.embree4_scene import Embree4Accelerator
    from raytrace.pipeline.fused import FusedCall
    from raytrace.pipeline.options import RenderOptions, RenderStats
    from raytrace.pipeline.prepare import prepare
    from raytrace.pipeline.render import render
    from raytrace.pipeline.tiles import block_order

    w, h, spp = args.size
    scene = sphere_scene(w, h, spp, 6, diffuse_only=True)
    prepared = prepare(scene)
    calls = [c for tile in record_rays(prepared, scene, 2) for c in tile]
    primary = [c for c in calls if c[0] == "intersect"]
    shadow = [c for c in calls if c[0] == "occluded"]
    n_primary = sum(len(c[2]) for c in primary)
    n_shadow = sum(len(c[1]) for c in shadow)
    sphere, plane = geometry.build_meshes(scene)
    origin = prepared.accel.origin
    engines = {"as rendered": prepared.accel,
               "sphere alone": Embree4Accelerator([sphere], origin=origin),
               "plane alone": Embree4Accelerator([plane], origin=origin)}
    for k in (4, 16, 64):
        engines[f"plane as {k}x{k} grid"] = Embree4Accelerator([sphere, grid_plane(plane, k)],
                                                             origin=origin)
    engines["not robust"] = Embree4Accelerator([sphere, plane], origin=origin, robust=False)
    exact_scene = sphere_scene(w, h, spp, diffuse_only=True, exact=True)
    exact = prepare(exact_scene)
    if np.array_equal(exact.accel.origin, origin):      # the same frame: the same rays
        engines["exact sphere"] = exact.accel
    times = {name: ([], []) for name in engines}
    for _ in range(args.rounds):
        for name, engine in engines.items():
            for calls_, out in ((primary, times[name][0]), (shadow, times[name][1])):
                t = time.thread_time()
                cast_calls(engine, calls_, True)
                out.append(time.thread_time() - t)
    lines = [f"{w}x{h} / {spp} spp: {n_primary:,} primary and {n_shadow:,} shadow rays, 1 thread, "
             f"medians of {args.rounds} interleaved rounds; load average {load[0]:.2f} at start",
             "", "Embree 4 packet queries alone (CPU per ray):"]
    base = [statistics.median(x) for x in times["as rendered"]]
    for name, (p, s) in times.items():
        p, s = statistics.median(p), statistics.median(s)
        lines.append(f"  {name:22s} primary {1e6 * p / n_primary:6.3f} us ({p / base[0]:.2f}x)   "
                     f"shadow {1e6 * s / max(n_shadow, 1):6.3f} us ({s / base[1]:.2f}x)")

    frame = CameraFrame.from_camera(scene.camera, w, h)
    call = FusedCall(prepared, frame, spp, RenderOptions(threads=1))
    order = block_order(w, h)
    row = order // w
    horizon = int(round(h * 0.32))           # the plane's far edge is at row 48 of 150
    low = int(round(h * 0.64))               # below the sphere: the near floor
    bands = {f"rows 0-{horizon - 1} (sky, sphere top)": order[row < horizon],
             f"rows {horizon}-{low - 1} (horizon, sphere)": order[(row >= horizon) & (row < low)],
             f"rows {low}-{h - 1} (near floor, sphere foot)": order[row >= low]}
    out = np.empty((w * h, 3), np.float32)
    lines += ["", "The compiled render by band of rows (CPU per pixel, its stage split):"]
    for name, pixels in bands.items():
        pixels = np.ascontiguousarray(pixels)
        cpu = []
        for _ in range(args.rounds):
            t = time.thread_time()
            call.tile(pixels, pixels, out)
            cpu.append(time.thread_time() - t)
        stats = call.collect(RenderStats())
        c = statistics.median(cpu)
        split = ", ".join(f"{k} {100 * v / max(sum(stats.seconds.values()), 1e-12):.0f}%"
                          for k, v in stats.seconds.items())
        lines.append(f"  {name:38s} {1e6 * c / len(pixels):5.2f} us/pixel, "
                     f"{stats.rays['shadow'] / args.rounds / len(pixels):.2f} shadow rays/pixel; "
                     f"{split}")
    lines += ["", "The compiled render, whole frame (CPU per ray, primary + shadow, 1 thread):"]
    whole = {"icosphere (subdivisions 6)": (scene, prepared), "exact sphere": (exact_scene, exact)}
    cpu = {name: [] for name in whole}
    rays = {}
    for _ in range(args.rounds):
        for name, (sc, prep) in whole.items():
            stats = RenderStats()
            t = time.thread_time()
            render(sc, prepared=prep, options=RenderOptions(threads=1), stats=stats, threads=1)
            cpu[name].append(time.thread_time() - t)
            rays[name] = stats.rays["primary"] + stats.rays["shadow"]
    base = statistics.median(cpu["icosphere (subdivisions 6)"])
    for name, c in cpu.items():
        c = statistics.median(c)
        lines.append(f"  {name:28s} {1e6 * c / rays[name]:6.3f} us per ray ({rays[name]:,} rays, "
                     f"{1e3 * c:.1f} ms; {c / base:.2f}x)")
    lines.append(f"load average {os.getloadavg()[0]:.2f} at end")
    print("\n".join(lines))
    if args.report:
        commit = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"],
                                capture_output=True, text=True, check=False).stdout.strip()
        command = "python tools/ray_costs.py " + " ".join(sys.argv[1:] if argv is None else argv)
        args.report.write_text("\n".join(
            [f"# Ray costs of the diffuse scene, {datetime.date.today().isoformat()}", "",
             f"Commit `{commit}`; command: `{command}`; {os.cpu_count()} cores.", "", "```",
             *lines, "```", ""]))
        print(f"wrote {args.report}")


if __name__ == "__main__":
    main()
