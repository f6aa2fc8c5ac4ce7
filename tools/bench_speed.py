"""Speed of the renderer against its floor (bare Embree), its variants, and Mitsuba 3.

    python tools/bench_speed.py                 # everything but the 4096² memory run
    python tools/bench_speed.py --memory        # also: peak memory of a 4096x4096, 16 spp render
    python tools/bench_speed.py --quick         # fewer repeats, no 2M-triangle mesh

Every figure is measured in this one run; times are medians of ``--repeats`` runs, and each
comparison interleaves its two sides so a change in machine load hits both alike. The floor is
the bare embreex time for exactly the rays our render casts (recorded from it), cast with the
same thread count and the same batches. Wall time is what a user waits for; CPU time (summed
over threads) is steadier on a shared machine, and both are printed.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from raytrace.render import RenderOptions, RenderStats, prepare, render  # noqa: E402
from raytrace.scene import load_scene  # noqa: E402

SHOWCASE = ROOT / "scenes" / "showcase.yaml"


# --------------------------------------------------------------------------------------------
# Measuring
# --------------------------------------------------------------------------------------------

def timed(fn):
    """(wall seconds, CPU seconds of the process) of one call."""
    w, c = time.perf_counter(), time.process_time()
    fn()
    return time.perf_counter() - w, time.process_time() - c


def interleaved(fns: dict, repeats: int) -> dict:
    """Median (wall, cpu) of each function, run in turn ``repeats`` times."""
    samples = {k: [] for k in fns}
    for _ in range(repeats):
        for k, fn in fns.items():
            samples[k].append(timed(fn))
    return {k: (statistics.median(s[0] for s in v), statistics.median(s[1] for s in v))
            for k, v in samples.items()}


class RecordingScene:
    """Stands in for the embreex scene inside an Accelerator and keeps a copy of every call."""

    def __init__(self, scene):
        self.scene, self.calls = scene, []

    def run(self, origins, directions, dists=None, query="INTERSECT", output=None):
        self.calls.append((origins.copy(), directions.copy(), None if dists is None else dists.copy(),
                           query, output))
        return self.scene.run(origins, directions, dists=dists, query=query, output=output)


def record_rays(prepared, scene, threads):
    """Render once, recording the Embree calls (one primary batch and one shadow batch per
    light per tile). Returns the calls and the render's stats."""
    accel = prepared.accel
    real = accel._scene
    accel._scene = RecordingScene(real)
    try:
        stats = RenderStats()
        render(scene, options=RenderOptions(threads=threads), prepared=prepared, stats=stats)
        return accel._scene.calls, stats
    finally:
        accel._scene = real


def floor_fn(prepared, calls, threads):
    """Cast the recorded rays through bare embreex, the same batches on the same threads."""
    embree = prepared.accel._scene

    def cast(call):
        o, d, dists, query, output = call
        return embree.run(o, d, dists=None if dists is None else dists.copy(), query=query, output=output)

    if threads == 1:
        return lambda: [cast(c) for c in calls]
    pool = ThreadPoolExecutor(max_workers=threads)
    return lambda: list(pool.map(cast, calls))


def ours_fn(prepared, scene, threads):
    return lambda: render(scene, options=RenderOptions(threads=threads), prepared=prepared)


def fmt(wc):
    return f"{wc[0]:7.3f} s wall, {wc[1]:7.3f} s CPU"


# --------------------------------------------------------------------------------------------
# Scenes
# --------------------------------------------------------------------------------------------

def variant(scene, shadows=True, specular=True):
    lights = tuple(dataclasses.replace(l, shadows=l.shadows and shadows) for l in scene.lights)
    mats = {k: (m if specular else dataclasses.replace(m, specular=(0.0, 0.0, 0.0)))
            for k, m in scene.materials.items()}
    return dataclasses.replace(scene, lights=lights, materials=mats)


def terrain_scene(directory: Path, n: int = 1000):
    """A 2·n² triangle height field (2M for n = 1000) as a binary PLY, and a scene viewing it."""
    import trimesh

    ply = directory / f"terrain_{n}.ply"
    if not ply.exists():
        x, z = np.meshgrid(np.linspace(-5, 5, n + 1), np.linspace(-5, 5, n + 1))
        y = 0.4 * np.sin(1.7 * x) * np.cos(1.3 * z) + 0.15 * np.sin(5.1 * x + 2.3 * z)
        vertices = np.stack([x, y, z], axis=-1).reshape(-1, 3)
        i = np.arange(n)[:, None] * (n + 1) + np.arange(n)[None, :]
        quads = np.stack([i, i + n + 1, i + n + 2, i + 1], axis=-1).reshape(-1, 4)
        faces = np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]])
        trimesh.Trimesh(vertices, faces, process=False).export(ply)
    yaml = directory / f"terrain_{n}.yaml"
    yaml.write_text(f"""
camera: {{position: [0, 4.5, 7.5], look_at: [0, 0, 0], fov: 50}}
image: {{width: 640, height: 480, samples: 1}}
ambient: 0.05
lights:
  - {{type: directional, direction: [-0.6, -0.5, -0.4], shadows: true}}
  - {{type: directional, direction: [0.7, -0.6, 0.2], color: 0.3, shadows: false}}
materials:
  ground: {{diffuse: [0.5, 0.6, 0.4], specular: 0.2, exponent: 32}}
objects:
  - {{mesh: {ply.name}, material: ground, normals: smooth}}
""")
    return yaml, ply


# --------------------------------------------------------------------------------------------
# Sections
# --------------------------------------------------------------------------------------------

def against_floor(name, scene, repeats, results, threads=(2, 1)):
    prepared = prepare(scene)
    render(scene, prepared=prepared)                       # warm caches
    print(f"\n== {name}: {scene.image.width}x{scene.image.height}, {scene.image.samples} spp, "
          f"{len(prepared.geometry.faces):,} triangles")
    out = {}
    for t in threads:
        calls, stats = record_rays(prepared, scene, t)
        m = interleaved({"ours": ours_fn(prepared, scene, t), "floor": floor_fn(prepared, calls, t)}, repeats)
        ratio = m["ours"][0] / m["floor"][0]
        out[t] = {"ours": m["ours"], "floor": m["floor"], "ratio_wall": ratio,
                  "ratio_cpu": m["ours"][1] / m["floor"][1], "rays": dict(stats.rays)}
        print(f"  {t} thread{'s' if t > 1 else ' '}: ours {fmt(m['ours'])} | Embree floor {fmt(m['floor'])}"
              f" | ratio {ratio:.2f} wall, {out[t]['ratio_cpu']:.2f} CPU")
        if t == threads[0]:
            total = sum(stats.seconds.values())
            shares = ", ".join(f"{k} {100 * v / total:.0f}%" for k, v in stats.seconds.items())
            print(f"  rays: {', '.join(f'{k} {v:,}' for k, v in stats.rays.items())}")
            print(f"  work: {', '.join(f'{k} {v:,}' for k, v in stats.work.items())}")
            print(f"  stage shares (CPU): {shares}")
            out["shares"] = {k: v / total for k, v in stats.seconds.items()}
    if 1 in out and 2 in out:
        out["speedup_2_vs_1"] = out[1]["ours"][0] / out[2]["ours"][0]
        out["floor_speedup_2_vs_1"] = out[1]["floor"][0] / out[2]["floor"][0]
        print(f"  2 threads vs 1: ours {out['speedup_2_vs_1']:.2f}x faster, "
              f"floor {out['floor_speedup_2_vs_1']:.2f}x")
    results[name] = out
    return prepared


def variants(scene, repeats, results):
    print("\n== showcase variants (2 threads; cost relative to the full showcase)")
    kinds = {"full": variant(scene), "shadows off": variant(scene, shadows=False),
             "no specular": variant(scene, specular=False),
             "no shadows, no specular": variant(scene, shadows=False, specular=False)}
    prepared = {k: prepare(s) for k, s in kinds.items()}
    m = interleaved({k: ours_fn(prepared[k], s, 2) for k, s in kinds.items()}, repeats)
    for k in kinds:
        print(f"  {k:24s} {fmt(m[k])}  = {m[k][0] / m['full'][0]:.2f} of full (wall), "
              f"{m[k][1] / m['full'][1]:.2f} (CPU)")
    results["variants"] = {k: {"time": v, "relative_wall": v[0] / m["full"][0],
                               "relative_cpu": v[1] / m["full"][1]} for k, v in m.items()}


def setup_cost(yaml, ply, results):
    import trimesh
    from embreex import rtcore_scene
    from embreex.mesh_construction import TriangleMesh

    print(f"\n== scene set-up: {ply.name}")
    scene = load_scene(yaml)

    def ours():
        p = prepare(scene)
        return p.setup_seconds

    def bare():
        t0 = time.perf_counter()
        mesh = trimesh.load(str(ply), process=False)
        t1 = time.perf_counter()
        normals = mesh.vertex_normals
        t2 = time.perf_counter()
        es = rtcore_scene.EmbreeScene()
        keep = TriangleMesh(es, np.ascontiguousarray(mesh.vertices, np.float32),
                            np.ascontiguousarray(mesh.faces, np.int32))
        es.run(np.zeros((1, 3), np.float32), np.array([[0, 0, 1]], np.float32), output=1)
        t3 = time.perf_counter()
        del keep, normals
        return {"trimesh load": t1 - t0, "trimesh vertex normals": t2 - t1, "embree": t3 - t2}

    rows = {"ours": [], "bare": []}
    for _ in range(3):
        for k, fn in (("ours", ours), ("bare", bare)):
            t = time.perf_counter()
            parts = fn()
            rows[k].append((time.perf_counter() - t, parts))
    med = {k: sorted(v, key=lambda r: r[0])[1] for k, v in rows.items()}
    for k, (total, parts) in med.items():
        print(f"  {k:5s} {total:6.2f} s: " + ", ".join(f"{n} {s:.2f}" for n, s in parts.items()))
    ratio = med["ours"][0] / med["bare"][0]
    print(f"  ours / (trimesh + Embree alone) = {ratio:.2f}")
    results["setup"] = {"ours": med["ours"], "bare": med["bare"], "ratio": ratio}


def mitsuba_scene(scene, mi, directory: Path):
    """The showcase for Mitsuba 3: same camera, film, world-space meshes (as PLY files; smooth
    ones get Mitsuba's own vertex normals) and lights; diffuse for Lambert materials, rough
    plastic for the Blinn-Phong porcelain; direct illumination with one emitter sample and no
    BSDF sample per camera sample."""
    import trimesh

    from raytrace.geometry import build_meshes

    cam = scene.camera
    d = {"type": "scene",
         "integrator": {"type": "direct", "emitter_samples": 1, "bsdf_samples": 0},
         "sensor": {"type": "perspective", "fov": cam.fov, "fov_axis": "y",
                    "to_world": mi.ScalarTransform4f().look_at(origin=list(cam.position),
                                                              target=list(cam.look_at), up=list(cam.up)),
                    "film": {"type": "hdrfilm", "width": scene.image.width, "height": scene.image.height,
                             "rfilter": {"type": "box"}},
                    "sampler": {"type": "independent", "sample_count": scene.image.samples}}}
    for i, mesh in enumerate(build_meshes(scene)):
        path = directory / f"mesh{i}.ply"
        if not path.exists():
            trimesh.Trimesh(mesh.vertices, mesh.faces, process=False).export(path)
        mat = scene.materials.get(mesh.material)
        diffuse = list(mat.diffuse) if mat else [0.8, 0.8, 0.8]
        if mat is not None and mat.has_specular:
            bsdf = {"type": "roughplastic", "diffuse_reflectance": {"type": "rgb", "value": diffuse},
                    "alpha": 0.15}
        else:
            bsdf = {"type": "diffuse", "reflectance": {"type": "rgb", "value": diffuse}}
        d[f"mesh{i}"] = {"type": "ply", "filename": str(path), "face_normals": not mesh.smooth, "bsdf": bsdf}
    for i, light in enumerate(scene.lights):
        d[f"light{i}"] = {"type": "directional", "direction": list(light.direction),
                          "irradiance": {"type": "rgb", "value": [c * light.intensity for c in light.color]}}
    return d


def mitsuba(scene, repeats, results, samples=(1, 4)):
    print("\n== Mitsuba 3 at equal samples (2 threads; render only, scene loading excluded)")
    try:
        import drjit as dr
        import mitsuba as mi
    except ImportError as exc:
        print(f"  not installed ({exc}); pip install -e '.[bench]'")
        results["mitsuba"] = {"error": str(exc)}
        return
    dr.set_thread_count(2)
    directory = Path(tempfile.mkdtemp(prefix="raytrace-mitsuba-"))
    out = {}
    for spp in samples:
        s = dataclasses.replace(scene, image=dataclasses.replace(scene.image, samples=spp))
        prepared = prepare(s)
        fns = {"ours": ours_fn(prepared, s, 2)}
        for v in ("scalar_rgb", "llvm_ad_rgb"):
            try:
                mi.set_variant(v)
                t = time.perf_counter()
                ms = mi.load_dict(mitsuba_scene(s, mi, directory))
                load = time.perf_counter() - t

                def go(ms=ms, v=v, mi=mi):
                    mi.set_variant(v)
                    img = mi.render(ms, spp=spp)
                    dr.eval(img)
                    dr.sync_thread()

                first = timed(go)      # llvm: includes compiling the kernel
                fns[v] = go
                out[(spp, v, "load")] = load
                out[(spp, v, "first")] = first
            except Exception as exc:  # report, never hide, why a variant cannot run here
                print(f"  {v}: cannot run here: {type(exc).__name__}: {str(exc).splitlines()[0]}")
                out[(spp, v, "error")] = str(exc)
        m = interleaved(fns, repeats)
        print(f"  {spp} spp: ours {fmt(m['ours'])}")
        for v in ("scalar_rgb", "llvm_ad_rgb"):
            if v in m:
                print(f"         {v:12s} {fmt(m[v])} (first render {out[(spp, v, 'first')][0]:.2f} s, "
                      f"load {out[(spp, v, 'load')]:.2f} s) -> ours is {m[v][0] / m['ours'][0]:.2f}x "
                      f"{'faster' if m[v][0] > m['ours'][0] else 'as fast'}")
        out[spp] = m
    results["mitsuba"] = {str(k): v for k, v in out.items()}


def memory(results):
    print("\n== peak memory: showcase at 4096x4096, 16 spp (268M primary rays), 2 threads")
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, "-m", "raytrace", "render", str(SHOWCASE), "--width", "4096", "--height",
               "4096", "--samples", "16", "--threads", "2", "-o", os.path.join(tmp, "big.exr"), "--stats"]
        t = time.perf_counter()
        proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, text=True)
        _, status, usage = os.wait4(proc.pid, 0)
        wall = time.perf_counter() - t
        stdout = proc.stdout.read()
    peak_mb = usage.ru_maxrss / 1024
    print(f"  exit {os.waitstatus_to_exitcode(status)}, {wall:.0f} s, peak RSS {peak_mb:.0f} MB "
          f"(target < 1536 MB)")
    for line in stdout.splitlines():
        if line.startswith(("rays", "stages")):
            print("  " + line)
    results["memory"] = {"peak_rss_mb": peak_mb, "seconds": wall}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--quick", action="store_true", help="3 repeats, skip the 2M-triangle mesh")
    ap.add_argument("--memory", action="store_true", help="also measure a 4096x4096 16 spp render")
    ap.add_argument("--no-mitsuba", action="store_true")
    ap.add_argument("--json", help="also write the figures here")
    args = ap.parse_args()
    repeats = 3 if args.quick else args.repeats
    print(f"load average {os.getloadavg()[0]:.2f} {os.getloadavg()[1]:.2f} at start, {os.cpu_count()} cores")
    results = {}
    showcase = load_scene(SHOWCASE)
    against_floor("showcase", showcase, repeats, results)
    variants(showcase, repeats, results)
    if not args.quick:
        work = Path(tempfile.gettempdir()) / "raytrace-bench"
        work.mkdir(exist_ok=True)
        yaml, ply = terrain_scene(work)
        against_floor("2M-triangle terrain", load_scene(yaml), max(3, repeats // 2), results, threads=(2,))
        setup_cost(yaml, ply, results)
    if not args.no_mitsuba:
        mitsuba(showcase, repeats, results)
    if args.memory:
        memory(results)
    print(f"\nload average {os.getloadavg()[0]:.2f} {os.getloadavg()[1]:.2f} at end")
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1, default=str))


if __name__ == "__main__":
    main()
