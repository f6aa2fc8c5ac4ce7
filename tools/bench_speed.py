"""Speed of a render against the code before the Embree 4 engine, bare Embree, and Mitsuba 3.

    python tools/bench_speed.py                       # the default mesh, 9 interleaved rounds
    python tools/bench_speed.py --mesh other.obj      # any mesh (subdivided to >= 100k triangles)
    python tools/bench_speed.py --report docs/benchmarks/2026-12-15-speed.md

The scene: a mesh of at least 100k triangles (default: the repo's bunny, subdivided once to 278k)
on a ground plane, lit by a sun that casts shadows, rendered at 640x480 / 1 spp and 200x150 /
16 spp. Each round renders, in turn: this code (1 and 2 threads), the code before issue 13
(``--before``, default commit b768978, checked out in a temporary git worktree), bare Embree
casting the very rays our render casts, and Mitsuba 3 ``llvm_ad_rgb``; figures are medians over
the rounds, so a change of machine load hits every side alike. Ours and the code before run in
two worker processes of the same form (scene prepared once, render timed inside the worker);
bare Embree and Mitsuba in this process. Every figure is printed against its target, and a
loop of pure arithmetic on 1 and 2 threads, in the same rounds, says how much of the 2 cores the
machine left us.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from functools import partial
from pathlib import Path

import numpy as np

from raytrace.framing import load_scene
from raytrace.pipeline.options import RenderOptions, RenderStats
from raytrace.pipeline.prepare import prepare
from raytrace.pipeline.render import render
from raytrace.pipeline.shade import render_tile
from raytrace.pipeline.tiles import block_order, fused_pixels_per_tile, run_tiles

ROOT = Path(__file__).resolve().parents[1]

DEFAULT_MESH = ROOT / "scenes" / "meshes" / "bunny.obj"
BEFORE = "b768978"
CONFIGS = ((640, 480, 1), (200, 150, 16))
TARGETS = {"before": 0.6, "mitsuba": {1: 1.0, 16: 1.25}, "scaling": 1.5}

WORKER = r"""
import sys, time
repo, yaml, out = sys.argv[1], sys.argv[2], sys.argv[3]
import numpy as np
import raytrace
assert raytrace.__file__.startswith(repo), raytrace.__file__
from raytrace import RenderOptions, prepare, render
from raytrace import load_scene
scene = load_scene(yaml)
prepared = prepare(scene)
for t in (1, 2):   # compile or load the kernels, warm the caches
    image = render(scene, options=RenderOptions(threads=t), prepared=prepared)
np.save(out, image)
print("ready", flush=True)
for line in sys.stdin:
    t = int(line)
    w, c = time.perf_counter(), time.process_time()
    render(scene, options=RenderOptions(threads=t), prepared=prepared)
    print(time.perf_counter() - w, time.process_time() - c, flush=True)
"""


class Worker:
    """A process rendering one scene with the raytrace package found in ``repo`` (first on
    its PYTHONPATH, ahead of the installed one)."""

    def __init__(self, repo: Path, yaml: Path, image: Path):
        env = dict(os.environ, PYTHONPATH=str(repo))
        self.proc = subprocess.Popen([sys.executable, "-c", WORKER, str(repo), str(yaml),
                                      str(image)],
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
                                     env=env, cwd=repo)
        line = self.proc.stdout.readline()
        if line.strip() != "ready":
            raise RuntimeError(f"worker for {repo} failed to start")
        self.image = image

    def render(self, threads: int):
        self.proc.stdin.write(f"{threads}\n")
        self.proc.stdin.flush()
        wall, cpu = map(float, self.proc.stdout.readline().split())
        return wall, cpu

    def close(self):
        self.proc.stdin.close()
        self.proc.wait(timeout=60)


# --------------------------------------------------------------------------------------------
# The scene
# --------------------------------------------------------------------------------------------

def bench_scene(mesh_path: Path, directory: Path, width: int, height: int, samples: int,
                min_triangles: int = 100_000) -> Path:
    """A YAML scene: the mesh (subdivided until it has ``min_triangles``, scaled to height 1.3,
    standing on the plane y = 0) on a 40 x 40 ground plane, a shadowed sun and a dim fill."""
    import trimesh

    ply = directory / "mesh.ply"
    if not ply.exists():
        mesh = trimesh.load(str(mesh_path), force="mesh", process=False)
        mesh = trimesh.Trimesh(mesh.vertices, mesh.faces, process=True)
        while len(mesh.faces) < min_triangles:
            mesh = mesh.subdivide()
        lo, hi = mesh.bounds
        mesh.apply_translation([-(lo[0] + hi[0]) / 2, -lo[1], -(lo[2] + hi[2]) / 2])
        mesh.apply_scale(1.3 / (hi[1] - lo[1]))
        mesh.export(ply)
    yaml = directory / f"bench_{width}x{height}_{samples}.yaml"
    yaml.write_text(f"""
camera: {{position: [0.4, 1.2, 3.4], look_at: [0.0, 0.6, 0.0], fov: 35}}
image: {{width: {width}, height: {height}, samples: {samples}, background: [0.02, 0.02, 0.03]}}
ambient: [0.05, 0.05, 0.05]
lights:
  - {{type: directional, direction: [-0.6, -1.0, -0.5], color: [1.0, 0.96, 0.9], shadows: true}}
  - {{type: directional, direction: [0.8, -0.4, 0.3], color: [0.2, 0.25, 0.35], shadows: false}}
materials:
  figure: {{diffuse: [0.8, 0.55, 0.45]}}
  floor: {{diffuse: [0.6, 0.6, 0.6]}}
objects:
  - {{mesh: {ply}, material: figure, normals: smooth}}
  - {{shape: plane, center: [0, 0, 0], normal: [0, 1, 0], size: 40, material: floor}}
""")
    return yaml


# --------------------------------------------------------------------------------------------
# Bare Embree on our rays
# --------------------------------------------------------------------------------------------

class Recorder:
    """Stands in for the Embree 4 engine in a Prepared and keeps a copy of every query. Its
    ``path`` sends renders down the per-stage pipeline, which casts the same rays as the
    compiled tiles (tests/test_tile.py checks the counts)."""

    path = "recorder"

    def __init__(self, engine):
        self.engine, self.calls = engine, []
        self.origin, self.description = engine.origin, engine.description

    def intersect(self, origins, directions):
        self.calls.append(("intersect", origins[:1].copy(), directions.copy(), None))
        return self.engine.intersect(origins, directions)

    def occluded(self, origins, directions, max_distance=None):
        tfar = None if max_distance is None else np.asarray(max_distance, np.float32).copy()
        self.calls.append(("occluded", origins.copy(), directions.copy(), tfar))
        return self.engine.occluded(origins, directions, max_distance)


def record_rays(prepared, scene, threads: int):
    """The Embree queries of one render, tile by tile as the compiled path cuts the image."""
    width, height, samples = scene.image.width, scene.image.height, scene.image.samples
    from raytrace.camera import CameraFrame

    recorder = Recorder(prepared.accel)
    recording = dataclasses.replace(prepared, accel=recorder)
    frame = CameraFrame.from_camera(scene.camera, width, height)
    order = block_order(width, height)
    n = width * height
    per_tile = fused_pixels_per_tile(n, samples, threads)
    tiles = []
    for s in range(0, n, per_tile):
        recorder.calls = []
        render_tile(recording, frame, order[s:s + per_tile], samples, RenderOptions(threads=1),
                    RenderStats())
        tiles.append(recorder.calls)
    return tiles


def cast_calls(engine, calls, coherent: bool):
    """Cast recorded queries ``calls`` ((kind, origins, directions, tfar) each) through the
    Embree 4 accelerator ``engine``'s packet kernels, and nothing else."""
    from raytrace import embree4

    for kind, o, d, tfar in calls:
        n = len(d) if kind == "intersect" else len(o)
        if kind == "intersect":
            embree4.intersect_rays(engine.intersect_fn, engine.scene_ptr, engine.width, coherent, o,
                                   d, np.empty(n, np.int32), np.empty(n, np.int32),
                                   np.empty(n, np.float32),
                                   np.empty(n, np.float32), np.empty(n, np.float32),
                                   np.empty((n, 3), np.float32), engine.sphere_geom,
                                   engine.sphere_data)
        else:
            t = np.full(1, np.inf, np.float32) if tfar is None else tfar
            embree4.occluded_rays(engine.occluded_fn, engine.scene_ptr, engine.width, coherent, o,
                                  d, t, np.empty(n, np.bool_), engine.sphere_data)


def floor_fn(engine, tiles, threads: int):
    """Cast the recorded queries through Embree 4's packet kernels, tile by tile on the same
    pool of threads: every ray our render casts, none of its other work."""
    def cast(calls):
        cast_calls(engine, calls, True)

    return lambda: run_tiles(cast, tiles, threads)


def spin_fn(threads: int):
    """A fixed amount of pure arithmetic split into 8 pieces on ``threads`` threads of the
    render's pool: how much of the 2 cores the machine left us, beside the render's own
    2-thread figures (2.0x between 1 and 2 threads when both cores are free)."""
    from numba import njit

    @njit(nogil=True)
    def spin(n):
        x = 0.0
        for i in range(n):
            x = x * 0.999999 + i
        return x

    spin(10)
    return lambda: run_tiles(lambda n: spin(n), [500_000] * 8, threads)


def engine_settings(prepared, scene, repeats: int) -> list[str]:
    """The Embree 4 settings (config.EMBREE_*) measured on the render's own rays, one thread:
    packet width 4/8/16, the robust flag, build quality, and the coherent flag, interleaved."""
    from raytrace import embree4
    from raytrace.geometry import build_meshes

    calls = [c for tile in record_rays(prepared, scene, 1) for c in tile]
    meshes = build_meshes(scene)
    variants = {}
    for robust in (True, False):
        for quality in ("low", "medium", "high"):
            for width in embree4.WIDTHS:
                variants[(robust, quality, width)] = embree4.Embree4Accelerator(
                    meshes, prepared.accel.origin, width=width, robust=robust, quality=quality)

    by_kind = {kind: [c for c in calls if c[0] == kind] for kind in ("intersect", "occluded")}

    def cast(engine, coherent, kind):
        cast_calls(engine, by_kind[kind], coherent)

    fns = {(key, coherent, kind): (lambda e=e, c=coherent, k=kind: cast(e, c, k))
           for key, e in variants.items() for coherent in (True, False)
           for kind in ("intersect", "occluded")}
    times = {k: [] for k in fns}
    for _ in range(repeats):
        for k, f in fns.items():
            times[k].append(timed(f)[1])
    med = {k: statistics.median(v) for k, v in times.items()}
    base = (med[((True, "medium", 16), True, "intersect")],
            med[((True, "medium", 16), True, "occluded")])
    out = ["\n== Embree 4 settings on this render's rays (1 thread, CPU ms; relative to robust, "
           "medium, "
           f"16, coherent: {1e3 * base[0]:.1f} ms primary, {1e3 * base[1]:.1f} ms shadow)"]
    for (robust, quality, width) in variants:
        row = []
        for coherent in (True, False):
            p, q = (med[((robust, quality, width), coherent, "intersect")],
                    med[((robust, quality, width), coherent, "occluded")])
            row.append(f"{'coherent' if coherent else 'incoherent'} {p / base[0]:.2f} / "
                       f"{q / base[1]:.2f}")
        out.append(f"  {'robust' if robust else 'fast  '} {quality:6s} packets of {width:2d}: "
                   "primary / shadow "
                   + ", ".join(row))
    return out


def tile_sweep(repeats: int) -> list[str]:
    """config.FUSED_TILES_PER_THREAD and FUSED_MIN_TILE_RAYS on 2 threads, interleaved, in this
    process: the renders small enough for them to matter (bench_accuracy's diffuse scene,
    raytrace.testing.scenes.showcase_like, at 200x150: 1 spp, adaptive 2 and 4; bench_speed's
    mesh scene at 200x150 / 1 spp). The larger renders' tiles are set by FUSED_TILE_RAYS alone."""
    from raytrace import config
    from raytrace.framing import scene_from_dict
    from raytrace.testing.scenes import showcase_like

    work = Path(tempfile.mkdtemp(prefix="raytrace-bench-"))
    scenes = {}
    for samples, adaptive in ((1, False), (2, True), (4, True)):
        d = showcase_like(200, 150, samples, 6, diffuse_only=True)
        d["image"]["adaptive"] = adaptive
        scenes[f"diffuse 200x150, {'adaptive ' if adaptive else ''}{samples} spp"] = (
            scene_from_dict(d))
    scenes["mesh 200x150, 1 spp"] = load_scene(bench_scene(DEFAULT_MESH, work, 200, 150, 1))
    prepared = {name: prepare(scene) for name, scene in scenes.items()}
    current = (config.FUSED_TILES_PER_THREAD, config.FUSED_MIN_TILE_RAYS)
    variants = [current] + [v for v in ((2, 1024), (4, 1024), (8, 1024), (16, 1024),
                                        (4, 2048), (4, 512)) if v != current]

    def run(name, variant):
        config.FUSED_TILES_PER_THREAD, config.FUSED_MIN_TILE_RAYS = variant
        try:
            return timed(lambda: render(scenes[name], options=RenderOptions(threads=2),
                                        prepared=prepared[name]))
        finally:
            config.FUSED_TILES_PER_THREAD, config.FUSED_MIN_TILE_RAYS = current

    spin = {t: partial(timed, spin_fn(t)) for t in (1, 2)}
    keys = [(name, v) for name in scenes for v in variants]
    for k in keys:
        run(*k)
    times = {k: [] for k in keys}
    spins = {1: [], 2: []}
    for r in range(repeats):
        # each round starts at another variant: the first render of a round ran slower
        for name in scenes:
            for v in variants[r % len(variants):] + variants[:r % len(variants)]:
                times[(name, v)].append(run(name, v))
        for t in (1, 2):
            spins[t].append(spin[t]())
    spin_ratio = median(spins[1])[0] / median(spins[2])[0]
    out = [f"\n== Tiles of small renders (2 threads, wall ms, medians of {repeats}; "
           f"relative to the current FUSED_TILES_PER_THREAD = {current[0]}, "
           f"FUSED_MIN_TILE_RAYS = {current[1]}); pure arithmetic {spin_ratio:.2f}x on 2 threads"]
    out.append("  " + " " * 34 + "".join(f"{f'{a}/thread, min {b}':>20s}" for a, b in variants))
    for name in scenes:
        base = median(times[(name, current)])[0]
        out.append(f"  {name:34s}" + "".join(
            f"{1e3 * median(times[(name, v)])[0]:8.2f} ({median(times[(name, v)])[0] / base:.2f})"
            .rjust(20) for v in variants))
    return out


# --------------------------------------------------------------------------------------------
# Mitsuba 3
# --------------------------------------------------------------------------------------------

def mitsuba_scene(scene, mi, directory: Path):
    """The scene for Mitsuba 3: same camera, film (box filter), world-space meshes as PLY
    (smooth ones with Mitsuba's vertex normals) and directional lights; diffuse BSDFs; direct
    illumination with one emitter sample and no BSDF sample per camera sample."""
    import trimesh

    from raytrace.geometry import build_meshes

    cam = scene.camera
    d = {"type": "scene",
         "integrator": {"type": "direct", "emitter_samples": 1, "bsdf_samples": 0},
         "sensor": {"type": "perspective", "fov": cam.fov, "fov_axis": "y",
                    "to_world": mi.ScalarTransform4f().look_at(origin=list(cam.position),
                                                              target=list(cam.look_at),
                                                               up=list(cam.up)),
                    "film": {"type": "hdrfilm", "width": scene.image.width,
                             "height": scene.image.height, "rfilter": {"type": "box"}},
                    "sampler": {"type": "independent", "sample_count": scene.image.samples}}}
    for i, mesh in enumerate(build_meshes(scene)):
        path = directory / f"mitsuba_mesh{i}.ply"
        if not path.exists():
            trimesh.Trimesh(mesh.vertices, mesh.faces, process=False).export(path)
        mat = scene.materials.get(mesh.material)
        diffuse = list(mat.diffuse) if mat else [0.8, 0.8, 0.8]
        d[f"mesh{i}"] = {"type": "ply", "filename": str(path), "face_normals": not mesh.smooth,
                         "bsdf": {"type": "diffuse",
                                  "reflectance": {"type": "rgb", "value": diffuse}}}
    for i, light in enumerate(scene.lights):
        d[f"light{i}"] = {"type": "directional", "direction": list(light.direction),
                          "irradiance": {"type": "rgb",
                                         "value": [c * light.intensity for c in light.color]}}
    return d


def mitsuba_fn(scene, directory: Path):
    """A function rendering the scene with llvm_ad_rgb on 2 threads (scene loaded and kernel
    compiled beforehand), or the reason it cannot run here."""
    try:
        import drjit as dr
        import mitsuba as mi

        dr.set_thread_count(2)
        mi.set_variant("llvm_ad_rgb")
        ms = mi.load_dict(mitsuba_scene(scene, mi, directory))
        spp = scene.image.samples

        def go():
            mi.set_variant("llvm_ad_rgb")
            img = mi.render(ms, spp=spp)
            dr.eval(img)
            dr.sync_thread()

        go()
        return go
    except Exception as exc:  # report, never hide, why Mitsuba cannot run here
        return f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}"


# --------------------------------------------------------------------------------------------
# Running
# --------------------------------------------------------------------------------------------

def timed(fn):
    w, c = time.perf_counter(), time.process_time()
    fn()
    return time.perf_counter() - w, time.process_time() - c


def median(samples):
    return statistics.median(s[0] for s in samples), statistics.median(s[1] for s in samples)


def before_tree(commit: str) -> Path:
    """A git worktree of ``commit`` in the temporary directory (made once, reused)."""
    path = Path(tempfile.gettempdir()) / f"raytrace-before-{commit}"
    if not (path / "raytrace").is_dir():
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", "-f", str(path),
                        commit],
                       check=True, capture_output=True)
    return path


def verdict(ok: bool) -> str:
    return "reached" if ok else "NOT reached"


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mesh", type=Path, default=DEFAULT_MESH,
                    help="the figure's mesh (default: the repo's bunny)")
    ap.add_argument("--repeats", type=int, default=9, help="interleaved rounds (medians)")
    ap.add_argument("--before", default=BEFORE, help="the commit to compare against")
    ap.add_argument("--no-mitsuba", action="store_true")
    ap.add_argument("--engine", action="store_true",
                    help="also measure the Embree 4 settings (packet width, robust flag, build "
                         "quality, coherent flag)")
    ap.add_argument("--tiles", action="store_true",
                    help="only sweep the small renders' tiles (config.FUSED_TILES_PER_THREAD, "
                         "FUSED_MIN_TILE_RAYS)")
    ap.add_argument("--report", type=Path, help="write the figures as a Markdown report here")
    args = ap.parse_args()
    load_start = os.getloadavg()
    print(f"load average {load_start[0]:.2f} {load_start[1]:.2f} {load_start[2]:.2f} at start, "
          f"{os.cpu_count()} cores")
    work = Path(tempfile.mkdtemp(prefix="raytrace-bench-"))
    before = None if args.tiles else before_tree(args.before)
    lines, rows = [], []

    for width, height, samples in () if args.tiles else CONFIGS:
        yaml = bench_scene(args.mesh, work, width, height, samples)
        scene = load_scene(yaml)
        prepared = prepare(scene)
        name = f"{width}x{height} / {samples} spp"
        ours = Worker(ROOT, yaml, work / "ours.npy")
        old = Worker(before, yaml, work / "before.npy")
        diff = float(np.abs(np.load(ours.image) - np.load(old.image)).max())
        tiles = {t: record_rays(prepared, scene, t) for t in (1, 2)}
        fns = {("ours", 1): partial(ours.render, 1), ("ours", 2): partial(ours.render, 2),
               ("before", 1): partial(old.render, 1), ("before", 2): partial(old.render, 2),
               ("embree", 1): floor_fn(prepared.accel, tiles[1], 1),
               ("embree", 2): floor_fn(prepared.accel, tiles[2], 2),
               ("spin", 1): spin_fn(1), ("spin", 2): spin_fn(2)}
        mitsuba = None if args.no_mitsuba else mitsuba_fn(scene, work)
        if callable(mitsuba):
            fns[("mitsuba", 2)] = mitsuba
        # every side returns (wall, CPU) seconds: the workers time inside themselves, the
        # in-process sides are timed around the call
        for k in fns:
            if k[0] not in ("ours", "before"):
                fns[k] = partial(timed, fns[k])
        for f in fns.values():
            f()
        samples_of = {k: [] for k in fns}
        for _ in range(args.repeats):
            for k, f in fns.items():
                samples_of[k].append(f())
        m = {k: median(v) for k, v in samples_of.items()}
        ours.close()
        old.close()
        stats, shares = RenderStats(), RenderStats()
        render(scene, options=RenderOptions(threads=2), prepared=prepared, stats=stats)
        # the stage shares summed over renders: on a loaded machine one render's are noise
        for _ in range(4):
            render(scene, options=RenderOptions(threads=2), prepared=prepared, stats=shares)
        rows.append((name, m, diff, mitsuba, stats, shares))

    stamp = datetime.date.today().isoformat()
    commit = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"],
                            capture_output=True, text=True).stdout.strip()
    dirty = subprocess.run(["git", "-C", str(ROOT), "status", "--porcelain",
                            "--untracked-files=no"],
                           capture_output=True, text=True).stdout.strip()
    load_end = os.getloadavg()
    for name, m, diff, mitsuba, stats, shares in rows:
        samples = int(name.split("/")[1].split()[0])
        lines.append(f"\n== {name}, {stats.work['hits']:,} hits, rays {stats.rays['primary']:,} "
                     "primary + "
                     f"{stats.rays['shadow']:,} shadow")
        lines.append(f"  ray path: {stats.path}")
        lines.append(f"  largest pixel difference from the code before: {diff:.2e}")
        for t in (2, 1):
            o, b, e = m[("ours", t)], m[("before", t)], m[("embree", t)]
            ratio, cpu_ratio = o[0] / b[0], o[1] / b[1]
            lines.append(f"  {t} thread{'s' if t > 1 else ''}: ours {1e3 * o[0]:.1f} ms wall "
                         f"({1e3 * o[1]:.1f} CPU) | before {1e3 * b[0]:.1f} ms ({1e3 * b[1]:.1f}) "
                         f"| bare Embree {1e3 * e[0]:.1f} ms "
                         f"({1e3 * e[1]:.1f})")
            lines.append(f"    ours / before = {ratio:.2f} wall, {cpu_ratio:.2f} CPU (target <= "
                         f"{TARGETS['before']}: {verdict(ratio <= TARGETS['before'])} in wall "
                         f"time, {verdict(cpu_ratio <= TARGETS['before'])} in CPU time); "
                         f"ours / bare Embree = {o[0] / e[0]:.2f} wall, {o[1] / e[1]:.2f} CPU")
        scaling = m[("ours", 1)][0] / m[("ours", 2)][0]
        lines.append(f"  2 threads vs 1: ours {scaling:.2f}x (target >= {TARGETS['scaling']}: "
                     f"{verdict(scaling >= TARGETS['scaling'])}), before "
                     f"{m[('before', 1)][0] / m[('before', 2)][0]:.2f}x, bare Embree "
                     f"{m[('embree', 1)][0] / m[('embree', 2)][0]:.2f}x; pure arithmetic "
                     f"{m[('spin', 1)][0] / m[('spin', 2)][0]:.2f}x (the cores the machine "
                     "left us)")
        if ("mitsuba", 2) in m:
            mt = m[("mitsuba", 2)]
            q = m[("ours", 2)][0] / mt[0]
            target = TARGETS["mitsuba"][samples]
            lines.append(f"  Mitsuba 3 llvm_ad_rgb, 2 threads: {1e3 * mt[0]:.1f} ms wall; ours / "
                         f"Mitsuba = {q:.2f} "
                         f"(target <= {target}: {verdict(q <= target)})")
        else:
            lines.append(f"  Mitsuba 3 llvm_ad_rgb: not run ({mitsuba or 'disabled'})")
        total = sum(shares.seconds.values())
        lines.append("  stage shares (CPU, 2 threads, 4 renders): " + ", ".join(
            f"{k} {100 * v / total:.0f}%" for k, v in shares.seconds.items()))
    if args.tiles:
        lines += tile_sweep(args.repeats)
        load_end = os.getloadavg()
    if args.engine:
        yaml = bench_scene(args.mesh, work, *CONFIGS[0])
        scene = load_scene(yaml)
        lines += engine_settings(prepare(scene), scene, max(3, args.repeats // 2))
        load_end = os.getloadavg()
    lines.append(f"\nload average {load_end[0]:.2f} {load_end[1]:.2f} {load_end[2]:.2f} at end")
    print("\n".join(lines))
    if args.report:
        command = "python tools/bench_speed.py " + " ".join(
            a if not a.startswith("/") else f"<{Path(a).name}>" for a in sys.argv[1:])
        header = [f"# Speed, {stamp}", "",
                  f"Commit `{commit}`{' (with uncommitted changes)' if dirty else ''}; command: "
                  f"`{command}`; mesh `{args.mesh.name}`; machine "
                  f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores; load "
                  f"average {load_start[0]:.2f} at start, {load_end[0]:.2f} at end (other "
                  "processes shared the cores: only the ratios within this run mean anything).", "",
                  (f"Medians of {args.repeats} interleaved rounds, in this process." if args.tiles
                   else f"Medians of {args.repeats} interleaved rounds. *before* = commit "
                   f"{args.before} (embreex, per-stage pipeline); *bare Embree* = the same rays "
                   "cast through Embree 4's packet queries on the same threads, nothing else."),
                  "", "```"]
        args.report.parent.mkdir(parents=True, exist_ok=True)
        args.report.write_text("\n".join(header + [lines[0].lstrip("\n")] + lines[1:]
                                         + ["```", ""]))
        print(f"wrote {args.report}")


if __name__ == "__main__":
    main()
