"""Time against error: every way of rendering a scene, how long it takes, how far from the truth.

    pip install -e ".[test,bench]"       # flip-evaluator (test), matplotlib, mitsuba
    python tools/bench_accuracy.py       # a few minutes on 2 cores

Scenes (closed-form, so the truth is analytic.truth_render: float64, exact spheres and planes,
256 stratified samples per pixel and 1024 in edge pixels):
- ``sphere``: showcase-like: a Blinn-Phong sphere on a ground plane, a key light with shadows
  and a fill light. Sweeps icosphere subdivisions 1-7, samples per pixel 1-64 (1 = the pixel
  centre, more = stratified-jittered), adaptive sampling, the normal weighting of averaged
  normals, and the shading precision.
- ``diffuse``: the same sphere and plane, Lambert only, one directional light with shadows, no
  ambient: the scene Mitsuba 3 renders exactly (``direct`` integrator, ``directional`` emitter of
  irradiance pi c_l on a ``diffuse`` BSDF gives c_r c_l cos theta, with shadows). Ours (uniform and
  adaptive) and Mitsuba's scalar_rgb and llvm_ad_rgb at 1-256 samples, all in this one process.
  Both renderers run twice: on the exact sphere (ours ``exact: true``, in closed form;
  Mitsuba's own sphere: the comparison issue 13 set its target on, at equal geometry), and on our
  triangles (the 81,920-triangle icosphere of subdivisions 6, and llvm_ad_rgb on the same
  world-space triangles and vertex normals written as a PLY), printed as a second table.
- ``showcase`` (the bunny, scenes/showcase.yaml at its own 640x480 and at 240x180, where it is
  mostly edges): no closed form, so its reference is our own uniform 256-sample render of the
  same mesh: adaptive against uniform.

Adaptive against uniform 16 at equal error: the smallest adaptive sample count whose RMSE is no
worse than uniform 16's, timed against it in back-to-back pairs (its FLIP ratio is printed too).

Times are medians of 2-9 renders of an already-prepared scene (2 threads for everyone;
scene set-up is reported apart). Errors: RMSE of the linear image, the 99th percentile of the
absolute per-channel error, and mean FLIP (raytrace.compare, LDR, on the sRGB-encoded image).
Writes a CSV, a plot (time against RMSE, Pareto front marked) and prints the tables.
"""

from __future__ import annotations

import argparse
import csv
import itertools
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from raytrace.analytic import truth_render
from raytrace.camera import CameraFrame
from raytrace.framing import load_scene, scene_from_dict
from raytrace.pipeline.adaptive import render_adaptive
from raytrace.pipeline.options import RenderOptions, RenderStats
from raytrace.pipeline.prepare import prepare
from raytrace.pipeline.render import render
from raytrace.testing.scenes import showcase_like

ROOT = Path(__file__).resolve().parent.parent

THREADS = 2


# --------------------------------------------------------------------------------------------
# Scenes
# --------------------------------------------------------------------------------------------

def sphere_scene(width, height, samples=16, subdivisions=6, normals="auto", weighting="angle",
                 diffuse_only=False, exact=False):
    """raytrace.testing.scenes.showcase_like with the sphere's normal mode and weighting, or
    (``exact``) an exact sphere."""
    return scene_from_dict(showcase_like(width, height, samples, subdivisions,
                                         diffuse_only=diffuse_only,
                                         sphere={"exact": True} if exact else
                                         {"normals": normals, "normal_weighting": weighting}))


def mitsuba_dict(scene, mi, samples):
    """The diffuse scene for Mitsuba 3: its own exact sphere and rectangle, the same camera and
    box-filtered film, a stratified sampler, direct lighting with one emitter sample."""
    T = mi.ScalarTransform4f
    cam = scene.camera

    def diffuse(material):
        return {"type": "diffuse", "reflectance": {"type": "rgb", "value": list(material.diffuse)}}

    sphere, plane = scene.objects
    d = {"type": "scene",
         "integrator": {"type": "direct", "emitter_samples": 1, "bsdf_samples": 0},
         "sensor": {"type": "perspective", "fov": cam.fov, "fov_axis": "y",
                    "to_world": T().look_at(origin=list(cam.position), target=list(cam.look_at),
                                            up=list(cam.up)),
                    "film": {"type": "hdrfilm", "width": scene.image.width,
                             "height": scene.image.height,
                             "rfilter": {"type": "box"}, "pixel_format": "rgb"},
                    "sampler": {"type": "stratified", "sample_count": samples}},
         "ball": {"type": "sphere", "center": list(sphere.center), "radius": sphere.radius,
                  "bsdf": diffuse(scene.materials["ball"])},
         # Mitsuba's rectangle is [-1, 1]^2 in z = 0 facing +z: rotated to face +y, scaled to size
         "floor": {"type": "rectangle",
                   "to_world": T().translate(list(plane.center)).rotate([1, 0, 0], -90)
                                  .scale(plane.size[0] / 2),
                   "bsdf": diffuse(scene.materials["floor"])}}
    for i, light in enumerate(scene.lights):
        d[f"light{i}"] = {"type": "directional", "direction": list(light.direction),
                          "irradiance": {"type": "rgb",
                                         "value": [math.pi * c * light.intensity
                                                   for c in light.color]}}
    return d


# --------------------------------------------------------------------------------------------
# Measuring
# --------------------------------------------------------------------------------------------

def median_time(fn, first, warm=False):
    """(median seconds, last result) of repeated calls of ``fn``, whose first (warm-up) call
    took ``first`` seconds: about 1.5 s of repeats, 3 to 9 of them (quick renders are the
    noisiest on a shared machine); renders over 4 s are run once more and the first counts too,
    unless ``warm`` says it was a warm-up (a JIT compile)."""
    repeats = max(3, min(9, int(1.5 / max(first, 1e-3)))) if first < 4.0 else 1
    times = [] if warm or first < 4.0 else [first]
    result = None
    for _ in range(repeats):
        t = time.perf_counter()
        result = fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times), result


class Errors:
    """RMSE, 99th-percentile absolute error and mean FLIP against one truth image (FLIP: LDR, on
    the display-encoded images, through raytrace.compare, i.e. OpenImageIO's FLIP_diff)."""

    def __init__(self, truth):
        self.truth = truth.astype(np.float64)

    def __call__(self, image):
        from raytrace.io.compare import compare_images

        diff = image.astype(np.float64) - self.truth
        return {"rmse": float(np.sqrt((diff ** 2).mean())),
                "p99": float(np.percentile(np.abs(diff), 99)),
                "flip": float(compare_images(self.truth.astype(np.float32),
                                             image.astype(np.float32)).flip)}


def ours(scene, prepared, options, adaptive=False):
    def run():
        stats = RenderStats()
        if adaptive:
            frame = CameraFrame.from_camera(scene.camera, scene.image.width, scene.image.height)
            image, _ = render_adaptive(prepared, frame, scene.image.samples, options, stats)
        else:
            image = render(scene, options=options, prepared=prepared, stats=stats)
        return image, stats
    return run


def measure_ours(rows, errors, scene_name, group, label, scene, prepared=None, adaptive=False,
                 options=None, **fields):
    t = time.perf_counter()
    prepared = prepared or prepare(scene)
    setup = time.perf_counter() - t
    options = options or RenderOptions(threads=THREADS)
    run = ours(scene, prepared, options, adaptive)
    t = time.perf_counter()
    image, stats = run()
    first = time.perf_counter() - t
    seconds, (image, stats) = median_time(run, first)
    row = {"scene": scene_name, "group": group, "label": label, "renderer": "raytrace",
           "pattern": "adaptive" if adaptive
           else ("centre" if scene.image.samples == 1 else "stratified"),
           "samples": scene.image.samples, "seconds": seconds, "setup_seconds": setup,
           "primary_rays": stats.rays["primary"], **fields, **errors(image)}
    row["run"] = run                  # for equal_error's interleaved rounds (not in the CSV)
    rows.append(row)
    print(f"  {scene_name:8s} {label:34s} {seconds:8.3f} s  rays {row['primary_rays']:>9,}  "
          f"RMSE {row['rmse']:.5f}  p99 {row['p99']:.4f}  FLIP {row['flip']:.4f}", flush=True)
    return image, prepared


def interleaved_ratios(scene, prepared, adaptive_samples, rounds=7):
    """{samples: (median, min, max)} over ``rounds`` back-to-back renders (uniform, then adaptive
    at each of ``adaptive_samples``) of adaptive time / uniform time in the same round: on a
    shared machine the load changes between sweeps, less within a round."""
    options = RenderOptions(threads=THREADS)
    uniform = ours(scene, prepared, options)
    adaptive = {n: ours(scene.with_image(samples=n), prepared, options, adaptive=True)
                for n in adaptive_samples}
    uniform()
    for run in adaptive.values():
        run()
    ratios = {n: [] for n in adaptive}
    for _ in range(rounds):
        t = time.perf_counter()
        uniform()
        base = time.perf_counter() - t
        for n, run in adaptive.items():
            t = time.perf_counter()
            run()
            ratios[n].append((time.perf_counter() - t) / base)
    return {n: (statistics.median(r), min(r), max(r)) for n, r in ratios.items()}


def pareto(rows):
    """Mark the rows no other row beats on both time and RMSE."""
    for r in rows:
        r["pareto"] = not any(o is not r and o["seconds"] <= r["seconds"] and o["rmse"] <= r["rmse"]
                              and (o["seconds"] < r["seconds"] or o["rmse"] < r["rmse"])
                              for o in rows)


# --------------------------------------------------------------------------------------------
# The benchmark
# --------------------------------------------------------------------------------------------

def sweep_sphere(rows, width, height, max_subdivisions):
    print(f"\n== sphere ({width}x{height}): truth ...", flush=True)
    t = time.perf_counter()
    truth = truth_render(sphere_scene(width, height), threads=THREADS)
    print(f"  truth: {time.perf_counter() - t:.1f} s", flush=True)
    errors = Errors(truth)
    fixed = {"subdivisions": 6, "normals": "file", "weighting": "", "dtype": "float32"}

    prep6 = None
    for s in range(1, max_subdivisions + 1):
        scene = sphere_scene(width, height, 16, s)
        f = dict(fixed, subdivisions=s)
        image, prep = measure_ours(rows, errors, "sphere", "subdivisions", f"subdiv {s}, 16 spp",
                                   scene, **f)
        if s == 6:
            prep6 = prep

    base = sphere_scene(width, height, 1, 6)
    prep6 = prep6 or prepare(base)
    for n in (1, 2, 4, 8, 16, 32, 64):
        scene = base.with_image(samples=n)
        label = "centre, 1 spp" if n == 1 else f"stratified {n} spp"
        measure_ours(rows, errors, "sphere", "samples", label, scene, prep6, **fixed)
    for n in (2, 4, 9, 12, 14, 16, 20, 25, 64):
        scene = base.with_image(samples=n)
        measure_ours(rows, errors, "sphere", "adaptive", f"adaptive {n} spp", scene, prep6,
                     adaptive=True, **fixed)

    for s in (2, 4):
        for w in ("angle", "area", "uniform"):
            scene = sphere_scene(width, height, 16, s, normals="smooth", weighting=w)
            measure_ours(rows, errors, "sphere", "normals", f"subdiv {s}, averaged ({w})", scene,
                         **dict(fixed, subdivisions=s, normals="smooth", weighting=w))

    scene = base.with_image(samples=16)
    opt64 = RenderOptions(threads=THREADS, dtype=np.float64)
    render(base.with_image(width=8, height=8), options=opt64, prepared=prep6)  # JIT-compile float64
    img32 = render(scene, options=RenderOptions(threads=THREADS), prepared=prep6)
    img64, _ = measure_ours(rows, errors, "sphere", "dtype", "float64 shading, 16 spp", scene,
                            prep6, options=opt64, **dict(fixed, dtype="float64"))
    diff = float(np.abs(img64.astype(np.float64) - img32).max())
    rows[-1]["note"] = f"max |float64 - float32| = {diff:.2e}"
    print(f"  (float64 against float32 shading at 16 spp: largest pixel difference {diff:.2e})")
    pareto([r for r in rows if r["scene"] == "sphere"])
    return base.with_image(samples=16), prep6


def sweep_diffuse(rows, width, height, mitsuba):
    print(f"\n== diffuse ({width}x{height}): truth ...", flush=True)
    t = time.perf_counter()
    scene = sphere_scene(width, height, 1, diffuse_only=True, exact=True)
    mesh_scene = sphere_scene(width, height, 1, 6, diffuse_only=True)
    truth = truth_render(scene, threads=THREADS)
    print(f"  truth: {time.perf_counter() - t:.1f} s", flush=True)
    errors = Errors(truth)
    # ours on the exact sphere (issue 13's target lines), then on the icosphere of subdivisions
    # 6 (the information table against llvm_ad_rgb on the same triangles)
    for renderer, sc, fixed, prefix in (
            ("raytrace", scene, {"subdivisions": "", "normals": "exact sphere"}, ""),
            ("raytrace mesh", mesh_scene, {"subdivisions": 6, "normals": "file"}, "subdiv 6, ")):
        fixed = dict(fixed, weighting="", dtype="float32", renderer=renderer)
        prep = prepare(sc)
        for n in (1, 4, 16, 64, 256):
            label = prefix + ("centre, 1 spp" if n == 1 else f"stratified {n} spp")
            measure_ours(rows, errors, "diffuse", "uniform", label, sc.with_image(samples=n),
                         prep, **fixed)
        for n in (2, 4, 9, 16, 64, 256):
            measure_ours(rows, errors, "diffuse", "adaptive", f"{prefix}adaptive {n} spp",
                         sc.with_image(samples=n), prep, adaptive=True, **fixed)
    if mitsuba:
        for variant in ("scalar_rgb", "llvm_ad_rgb"):
            run_mitsuba(rows, errors, scene, variant)
        with tempfile.TemporaryDirectory(prefix="bench-accuracy-") as tmp:
            run_mitsuba(rows, errors, mesh_scene, "llvm_ad_rgb", mesh_dir=Path(tmp))


def write_ply(path: Path, vertices, faces, normals) -> None:
    """A binary little-endian PLY: vertices (V, 3) and normals (V, 3) as float32, faces (F, 3)
    as uint32 (Mitsuba's PLY loader reads vertex normals when they are there)."""
    vert = np.empty(len(vertices), dtype=[(k, "<f4") for k in ("x", "y", "z", "nx", "ny", "nz")])
    for i, k in enumerate("xyz"):
        vert[k], vert["n" + k] = vertices[:, i], normals[:, i]
    face = np.empty(len(faces), dtype=[("n", "u1"), ("v", "<u4", (3,))])
    face["n"], face["v"] = 3, faces
    header = ("ply\nformat binary_little_endian 1.0\n"
              f"element vertex {len(vert)}\n"
              + "".join(f"property float {k}\n" for k in ("x", "y", "z", "nx", "ny", "nz"))
              + f"element face {len(face)}\nproperty list uchar uint vertex_indices\n"
              "end_header\n")
    path.write_bytes(header.encode() + vert.tobytes() + face.tobytes())


def mitsuba_mesh_dict(scene, mi, samples, directory: Path):
    """mitsuba_dict with our tessellated sphere in place of Mitsuba's exact one: the same world-
    space triangles and the same unit vertex normals (ours are the sphere's own, ``normals:
    file``), so that both renderers trace equal geometry."""
    from raytrace.geometry import build_meshes

    d = mitsuba_dict(scene, mi, samples)
    ball = build_meshes(scene)[0]
    normals = np.zeros_like(ball.vertices)
    normals[ball.faces.reshape(-1)] = ball.corner_normals.reshape(-1, 3)
    path = directory / "mitsuba_ball.ply"
    write_ply(path, ball.vertices, ball.faces, normals)
    d["ball"] = {"type": "ply", "filename": str(path), "face_normals": False,
                 "bsdf": d["ball"]["bsdf"]}
    return d


def run_mitsuba(rows, errors, scene, variant, mesh_dir: Path | None = None):
    """Mitsuba 3 at 1-256 spp; with ``mesh_dir``, on our triangle sphere (mitsuba_mesh_dict,
    its PLY written there) and recorded as renderer "mitsuba <variant> mesh"."""
    name = f"mitsuba {variant}" + (" mesh" if mesh_dir else "")
    try:
        import drjit as dr
        import mitsuba as mi
        mi.set_variant(variant)
        dr.set_thread_count(THREADS)
    except Exception as exc:  # say why, never hide it
        print(f"  mitsuba {variant}: cannot run here: {type(exc).__name__}: "
              f"{str(exc).splitlines()[0]}")
        return
    for n in (1, 4, 16, 64, 256):
        t = time.perf_counter()
        ms = mi.load_dict(mitsuba_mesh_dict(scene, mi, n, mesh_dir) if mesh_dir
                          else mitsuba_dict(scene, mi, n))
        setup = time.perf_counter() - t

        def run(ms=ms, n=n):
            return np.array(mi.render(ms, spp=n, seed=0))   # np.array forces the evaluation

        t = time.perf_counter()
        image = run()                                        # llvm: compiles the kernel
        first = time.perf_counter() - t
        seconds, image = median_time(run, first, warm=variant.startswith("llvm"))
        row = {"scene": "diffuse", "group": "mitsuba", "label": f"{name} {n} spp",
               "renderer": name, "pattern": "stratified", "samples": n,
               "seconds": seconds, "setup_seconds": setup,
               "primary_rays": scene.image.width * scene.image.height * n,
               "subdivisions": 6 if mesh_dir else "",
               "normals": "file" if mesh_dir else "exact sphere", "weighting": "",
               "dtype": "float32",
               "note": f"first render {first:.2f} s", **errors(image)}
        row["run"] = run              # for equal_error's interleaved rounds (not in the CSV)
        rows.append(row)
        print(f"  {'diffuse':8s} {row['label']:34s} {seconds:8.3f} s  RMSE {row['rmse']:.5f}  "
              f"p99 {row['p99']:.4f}  FLIP {row['flip']:.4f}  ({row['note']})", flush=True)


def sweep_showcase(rows, width, height):
    name = f"showcase {width}x{height}"
    print(f"\n== {name} (bunny): reference = our uniform 256 spp ...", flush=True)
    scene = load_scene(ROOT / "scenes" / "showcase.yaml").with_image(width=width, height=height)
    prep = prepare(scene)
    t = time.perf_counter()
    reference = render(scene.with_image(samples=256), options=RenderOptions(threads=THREADS),
                       prepared=prep)
    print(f"  reference: {time.perf_counter() - t:.1f} s", flush=True)
    errors = Errors(reference)
    fixed = {"subdivisions": "", "normals": "file", "weighting": "", "dtype": "float32"}
    for n in (1, 4, 16, 64):
        label = "centre, 1 spp" if n == 1 else f"stratified {n} spp"
        measure_ours(rows, errors, name, "uniform", label, scene.with_image(samples=n), prep,
                     **fixed)
    # 20-36: where adaptive reaches uniform 16's FLIP on the bunny (issue 13's target)
    for n in (2, 4, 9, 12, 14, 16, 18, 20, 25, 27, 30, 36, 42, 49, 64):
        measure_ours(rows, errors, name, "adaptive", f"adaptive {n} spp",
                     scene.with_image(samples=n), prep, adaptive=True, **fixed)
    return name, scene.with_image(samples=16), prep


# --------------------------------------------------------------------------------------------
# Reporting
# --------------------------------------------------------------------------------------------

FIELDS = ["scene", "group", "label", "renderer", "pattern", "samples", "subdivisions", "normals",
          "weighting", "dtype", "seconds", "setup_seconds", "primary_rays", "rmse", "p99", "flip",
          "pareto", "note"]


def write_csv(rows, path):
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, FIELDS, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})


def print_table(rows, title):
    print(f"\n{title}")
    print(f"  {'setting':36s} {'time (s)':>9s} {'rays':>10s} {'RMSE':>8s} {'p99':>7s} {'FLIP':>7s} "
          " front")
    for r in sorted(rows, key=lambda r: r["seconds"]):
        print(f"  {r['label']:36s} {r['seconds']:9.3f} {r['primary_rays']:10,} {r['rmse']:8.5f} "
              f"{r['p99']:7.4f} {r['flip']:7.4f}  {'*' if r.get('pareto') else ''}")


def bracket(rs, level):
    """(rows, f) of a renderer's time/error front at RMSE ``level``: the two settings bracketing
    it and the log-log fraction between them ([a, b], f), or its fastest setting if that is
    already below the level ([a], 0: it cannot go faster); None if no setting reaches it."""
    front = sorted([r for r in rs if not any(o["seconds"] <= r["seconds"] and o["rmse"] < r["rmse"]
                                             for o in rs if o is not r)],
                   key=lambda r: r["seconds"])
    if not front or front[-1]["rmse"] > level:
        return None
    if front[0]["rmse"] <= level:
        return [front[0]], 0.0
    for a, b in itertools.pairwise(front):
        if a["rmse"] > level >= b["rmse"]:
            return [a, b], math.log(a["rmse"] / level) / math.log(a["rmse"] / b["rmse"])
    return None


def interpolated(seconds, f):
    """Seconds at the fraction ``f`` between the bracketing settings' ``seconds``, log-log."""
    if len(seconds) == 1:
        return seconds[0]
    return math.exp(math.log(seconds[0]) + f * math.log(seconds[1] / seconds[0]))


def time_to_reach(rs, level):
    """Seconds a renderer needs for RMSE ``level``: interpolated log-log between the two settings
    of its time/error front that bracket the level (bracket); (None, "") if none reaches it."""
    got = bracket(rs, level)
    if got is None:
        return None, ""
    pair, f = got
    return interpolated([r["seconds"] for r in pair], f), " .. ".join(short(r) for r in pair)


def interleaved_level(ours, llvm, rounds=7, calls=3):
    """(median, min, max of llvm_ad_rgb's time / ours; ours' and llvm's median seconds) over
    ``rounds`` at one error level, each round timing every bracketing setting of both (``calls``
    back-to-back calls each, their median) one after the other: the sweeps timed the two
    renderers minutes apart, and on a shared host the coarse levels' frames of a few
    milliseconds move by more than that."""
    settings = ours[0] + llvm[0]
    for r in settings:
        r["run"]()                                          # warm
    ratios, mine, theirs = [], [], []
    for _ in range(rounds):
        took = {}
        for r in settings:
            ts = []
            for _ in range(calls):
                t = time.perf_counter()
                r["run"]()
                ts.append(time.perf_counter() - t)
            took[id(r)] = statistics.median(ts)
        o = interpolated([took[id(r)] for r in ours[0]], ours[1])
        m = interpolated([took[id(r)] for r in llvm[0]], llvm[1])
        ratios.append(m / o)
        mine.append(o)
        theirs.append(m)
    return (statistics.median(ratios), min(ratios), max(ratios), statistics.median(mine),
            statistics.median(theirs))


def short(r):
    return r["label"].replace("stratified ", "").replace("mitsuba ", "").replace(" spp", "")


def equal_error(rows):
    """For each error level (Mitsuba llvm's RMSE at 1-256 spp, else our uniform ones), the time
    each renderer needs to reach it; then the same at equal geometry (the levels of llvm_ad_rgb
    on our triangle sphere, when it ran)."""
    diffuse = [r for r in rows if r["scene"] == "diffuse"]
    names = ("raytrace", "mitsuba scalar_rgb", "mitsuba llvm_ad_rgb", "mitsuba llvm_ad_rgb mesh",
             "raytrace mesh")
    by = {name: [r for r in diffuse if r["renderer"] == name] for name in names}
    levels = sorted({r["rmse"] for r in by["mitsuba llvm_ad_rgb"]}, reverse=True) or \
        sorted({r["rmse"] for r in by["raytrace"] if r["group"] == "uniform"}, reverse=True)
    print("\nEqual error (diffuse scene, exact spheres: ours exact: true, Mitsuba's sphere): "
          "seconds to reach each RMSE, interpolated log-log along each")
    print("renderer's own time/error front (the settings bracketing the level in brackets)")
    print(f"  {'RMSE':>8s}  {'raytrace (uniform+adaptive)':>36s}  {'Mitsuba scalar_rgb':>30s}  "
          f"{'Mitsuba llvm_ad_rgb':>30s}  {'llvm/ours':>9s} {'scalar/ours':>11s}")

    def cell(g):
        return f"{g[0]:7.3f} s [{g[1]}]" if g[0] is not None else "not reached"

    out = []
    for level in levels:
        got = {name: time_to_reach(rs, level) for name, rs in by.items()}
        o, s, llvm = got["raytrace"][0], got["mitsuba scalar_rgb"][0], got["mitsuba llvm_ad_rgb"][0]
        print(f"  {level:8.5f}  {cell(got['raytrace']):>36s}  "
              f"{cell(got['mitsuba scalar_rgb']):>30s}  {cell(got['mitsuba llvm_ad_rgb']):>30s}  "
              f"{(f'{llvm / o:.2f}x' if o and llvm else '-'):>9s} "
              f"{(f'{s / o:.2f}x' if o and s else '-'):>11s}")
        out.append({"level": level, **{k: v[0] for k, v in got.items()}})
    llvm_rows = by["mitsuba llvm_ad_rgb"]
    if llvm_rows and all("run" in r for r in llvm_rows):
        import mitsuba as mi
        mi.set_variant("llvm_ad_rgb")                   # the variant its rows' renders need
    for o in out:
        ours, llvm = o["raytrace"], o["mitsuba llvm_ad_rgb"]
        if ours and llvm:
            med, lo, hi, t_ours, t_llvm = interleaved_level(bracket(by["raytrace"], o["level"]),
                                                            bracket(llvm_rows, o["level"]))
            print(f"  target: at RMSE {o['level']:.5f} at least as fast as llvm_ad_rgb: "
                  f"{med:.2f}x (median of 7 interleaved rounds, {lo:.2f}-{hi:.2f}, ours "
                  f"{t_ours * 1e3:.1f} ms, llvm {t_llvm * 1e3:.1f} ms; {llvm / ours:.2f}x from "
                  "the sweeps) "
                  f"({'reached' if med >= 1.0 else 'NOT reached'})", flush=True)
    mesh = by["mitsuba llvm_ad_rgb mesh"]
    if mesh:
        print("\nEqual error on triangles (information: ours on the 81,920-triangle icosphere of "
              "subdivisions 6, llvm_ad_rgb on the same triangles and vertex normals; its own RMSE "
              "levels):")
        print(f"  {'RMSE':>8s}  {'raytrace subdiv 6 (uniform+adaptive)':>36s}  "
              f"{'llvm_ad_rgb, our mesh':>30s}  {'llvm/ours':>9s}")
        for level in sorted({r["rmse"] for r in mesh}, reverse=True):
            got = time_to_reach(by["raytrace mesh"], level), time_to_reach(mesh, level)
            o, m = got[0][0], got[1][0]
            print(f"  {level:8.5f}  {cell(got[0]):>36s}  {cell(got[1]):>30s}  "
                  f"{(f'{m / o:.2f}x' if o and m else '-'):>9s}")
    return out


def adaptive_flip_target(rows, name, scene, prepared, limit=0.3, target=True):
    """The target of issue 13: adaptive sampling at uniform 16's FLIP (not only its RMSE) in at
    most ``limit`` of uniform 16's time: the smallest adaptive count measured that reaches it,
    timed against uniform 16 in back-to-back rounds (interleaved_ratios; the sweep's ratio,
    from renders minutes apart, beside it). The target is the showcase at its own size
    (scenes/showcase.yaml's 640x480); other sizes (``target`` False) print the same line as
    information: at 240x180 the centre pass and the edges are a larger share of the frame
    (docs/performance.md)."""
    u = next((r for r in rows if r["scene"] == name and r["group"] in ("samples", "uniform")
              and r["samples"] == 16), None)
    ada = sorted([r for r in rows if r["scene"] == name and r["pattern"] == "adaptive"],
                 key=lambda r: r["samples"])
    if u is None or not ada:
        return
    good = next((r for r in ada if r["flip"] <= u["flip"]), None)
    head = (f"target ({name}): adaptive at uniform 16's FLIP in <= {limit}x its time" if target
            else f"information ({name}, not the target's size): adaptive at uniform 16's FLIP")
    if good is None:
        print(f"\n{head}: {'NOT reached ' if target else ''}"
              f"(no adaptive count measured, up to {ada[-1]['samples']}, reaches FLIP "
              f"{u['flip']:.4f})")
        return
    med, lo, hi = interleaved_ratios(scene, prepared, [good["samples"]])[good["samples"]]
    verdict = f" ({'reached' if med <= limit else 'NOT reached'})" if target else ""
    print(f"\n{head}: adaptive "
          f"{good['samples']} (FLIP {good['flip']:.5f} vs {u['flip']:.5f}) takes {med:.3f}x "
          f"(median of 7 back-to-back rounds, {lo:.3f}-{hi:.3f}; "
          f"{good['seconds'] / u['seconds']:.3f}x from the sweep){verdict}")


def adaptive_against_uniform(rows, name, scene, prepared):
    """Adaptive 16 against uniform 16, and adaptive at uniform 16's RMSE against uniform 16: the
    smallest adaptive count measured that is no worse, and the time interpolated log-log (in
    time ratio against RMSE) between it and the largest count above uniform 16's RMSE. Time
    ratios from back-to-back rounds (interleaved_ratios)."""
    u = next((r for r in rows if r["scene"] == name and r["group"] in ("samples", "uniform")
              and r["samples"] == 16), None)
    ada = sorted([r for r in rows if r["scene"] == name and r["pattern"] == "adaptive"],
                 key=lambda r: r["samples"])
    if u is None or not ada:
        return
    at16 = next((r for r in ada if r["samples"] == 16), None)
    below = next((r for r in ada if r["rmse"] <= u["rmse"]), None)
    above = next((r for r in reversed(ada) if r["rmse"] > u["rmse"]
                  and (below is None or r["samples"] < below["samples"])), None)
    ratios = interleaved_ratios(scene, prepared,
                                sorted({r["samples"] for r in (at16, below, above) if r}))

    def line(a, what):
        med, lo, hi = ratios[a["samples"]]
        print(f"\n{what} (adaptive {a['samples']}) vs uniform 16 ({name}): time {med:.3f}x (median "
              f"of 7 back-to-back rounds, {lo:.3f}-{hi:.3f}; {a['seconds'] / u['seconds']:.3f}x "
              f"from the sweep), rays {a['primary_rays'] / u['primary_rays']:.3f}x, RMSE "
              f"{a['rmse'] / u['rmse']:.3f}x, "
              f"FLIP {a['flip'] / u['flip']:.3f}x", flush=True)

    if at16:
        line(at16, "adaptive 16")
    if below is None:
        print(f"\nequal RMSE vs uniform 16 ({name}): no adaptive setting measured reaches it")
        return
    line(below, "no worse RMSE")
    if above is not None:
        f = math.log(above["rmse"] / u["rmse"]) / math.log(above["rmse"] / below["rmse"])
        ra, rb = ratios[above["samples"]][0], ratios[below["samples"]][0]
        ratio = math.exp(math.log(ra) + f * math.log(rb / ra))
        print(f"equal RMSE ({name}), interpolated between adaptive {above['samples']} and "
              f"{below['samples']}: "
              f"time {ratio:.3f}x uniform 16's", flush=True)


def time_error_axes(ax, matplotlib, title):
    """Log-log time against RMSE, with legend and grid, for both panels of the plot."""
    ax.set(xscale="log", yscale="log", xlabel="render time (s, median, 2 threads)",
           ylabel="RMSE against the truth", title=title)
    ax.legend(fontsize=8)
    ax.grid(True, which="both", alpha=0.3)
    ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
    ax.yaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())


def plot(rows, path):
    try:
        import matplotlib
        import matplotlib.ticker
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("matplotlib not installed (pip install -e '.[bench]'): no plot")
        return
    fig, axes = plt.subplots(1, 2, figsize=(13, 5.2))
    ax = axes[0]
    sphere = [r for r in rows if r["scene"] == "sphere"]
    markers = {"subdivisions": "o", "samples": "s", "adaptive": "D", "normals": "^", "dtype": "x"}
    for group, marker in markers.items():
        rs = [r for r in sphere if r["group"] == group]
        if rs:
            ax.scatter([r["seconds"] for r in rs], [r["rmse"] for r in rs], marker=marker,
                       label=group, s=36)
    front = sorted([r for r in sphere if r.get("pareto")], key=lambda r: r["seconds"])
    ax.plot([r["seconds"] for r in front], [r["rmse"] for r in front], "k--", lw=1,
            drawstyle="steps-post", label="Pareto front")
    for r in front:
        ax.annotate(r["label"], (r["seconds"], r["rmse"]), fontsize=7, xytext=(4, 3),
                    textcoords="offset points")
    time_error_axes(ax, matplotlib, "showcase-like sphere scene: every setting")

    ax = axes[1]
    diffuse = [r for r in rows if r["scene"] == "diffuse"]
    curves = [("raytrace uniform",
               lambda r: r["renderer"] == "raytrace" and r["group"] == "uniform", "s-"),
              ("raytrace adaptive",
               lambda r: r["renderer"] == "raytrace" and r["group"] == "adaptive", "D-"),
              ("raytrace uniform, subdiv 6 mesh",
               lambda r: r["renderer"] == "raytrace mesh" and r["group"] == "uniform", "s:"),
              ("Mitsuba 3 scalar_rgb", lambda r: r["renderer"] == "mitsuba scalar_rgb", "o--"),
              ("Mitsuba 3 llvm_ad_rgb", lambda r: r["renderer"] == "mitsuba llvm_ad_rgb", "^--"),
              ("Mitsuba 3 llvm_ad_rgb, our mesh",
               lambda r: r["renderer"] == "mitsuba llvm_ad_rgb mesh", "v:")]
    for name, pick, style in curves:
        rs = sorted([r for r in diffuse if pick(r)], key=lambda r: r["samples"])
        if rs:
            ax.plot([r["seconds"] for r in rs], [r["rmse"] for r in rs], style, label=name, ms=5)
            for r in rs:
                ax.annotate(str(r["samples"]), (r["seconds"], r["rmse"]), fontsize=7, xytext=(3, 3),
                            textcoords="offset points")
    time_error_axes(ax, matplotlib,
                    "diffuse scene: raytrace vs Mitsuba 3 (labels: samples per pixel)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    print(f"\nplot: {path}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, nargs=2, default=(200, 150), metavar=("W", "H"),
                    help="image size of the closed-form scenes (default 200 150)")
    ap.add_argument("--showcase-size", type=int, nargs=2, action="append", metavar=("W", "H"),
                    help="image size of the bunny showcase, repeatable (default: 640 480 and 240 "
                         "180)")
    ap.add_argument("--max-subdivisions", type=int, default=7)
    ap.add_argument("--no-mitsuba", action="store_true")
    ap.add_argument("--no-showcase", action="store_true")
    ap.add_argument("--showcase-only", action="store_true",
                    help="only the bunny showcase's sweep and its adaptive lines (issue 13's "
                         "FLIP target): no sphere, diffuse scene or Mitsuba")
    ap.add_argument("--csv", default=str(ROOT / "docs" / "bench_accuracy.csv"))
    ap.add_argument("--plot", default=str(ROOT / "docs" / "time_vs_error.png"))
    ap.add_argument("--report",
                    help="also write everything printed, with the commit, the command and "
                                     "the load average, as a Markdown report here")
    args = ap.parse_args(argv)
    if args.report:
        return with_report(args, argv)
    start = time.perf_counter()
    print(f"uptime: {subprocess.run(['uptime'], capture_output=True, text=True).stdout.strip()}")
    rows = []
    w, h = args.size
    pairs = {}
    if not args.showcase_only:
        pairs["sphere"] = sweep_sphere(rows, w, h, args.max_subdivisions)
        sweep_diffuse(rows, w, h, not args.no_mitsuba)
    showcases = []
    if not args.no_showcase:
        for size in args.showcase_size or [(640, 480), (240, 180)]:
            name, scene, prep = sweep_showcase(rows, *size)
            pairs[name] = (scene, prep)
            showcases.append(name)
            pareto([r for r in rows if r["scene"] == name])
    pareto([r for r in rows if r["scene"] == "diffuse"])

    if not args.showcase_only:
        print_table([r for r in rows if r["scene"] == "sphere"],
                    "sphere scene (showcase-like), * = on the Pareto front")
        print_table([r for r in rows if r["scene"] == "diffuse"],
                    "diffuse scene, ours and Mitsuba 3")
    for name in showcases:
        print_table([r for r in rows if r["scene"] == name],
                    f"{name} bunny (reference: ours at 256 spp)")
    if not args.showcase_only:
        equal_error(rows)
    for name in list(pairs):
        adaptive_against_uniform(rows, name, *pairs[name])
    own = load_scene(ROOT / "scenes" / "showcase.yaml").image
    for name in showcases:
        adaptive_flip_target(rows, name, *pairs[name],
                             target=name == f"showcase {own.width}x{own.height}")
    Path(args.csv).parent.mkdir(parents=True, exist_ok=True)
    write_csv(rows, args.csv)
    print(f"csv: {args.csv}")
    if not args.showcase_only:        # the plot's panels are the sphere and diffuse scenes
        Path(args.plot).parent.mkdir(parents=True, exist_ok=True)
        plot(rows, args.plot)
    print(f"\ntotal {time.perf_counter() - start:.0f} s; "
          f"uptime: {subprocess.run(['uptime'], capture_output=True, text=True).stdout.strip()}")
    return 0


def with_report(args, argv):
    """Run main without --report, keeping a copy of its output, and write the report."""
    import contextlib
    import datetime
    import io

    class Tee(io.TextIOBase):
        def __init__(self, *streams):
            self.streams = streams

        def write(self, text):
            for st in self.streams:
                st.write(text)
            return len(text)

        def flush(self):
            for st in self.streams:
                st.flush()

    rest = list(sys.argv[1:] if argv is None else argv)
    i = rest.index("--report")
    del rest[i:i + 2]
    load = os.getloadavg()
    copy = io.StringIO()
    with contextlib.redirect_stdout(Tee(sys.stdout, copy)):
        code = main(rest)
    commit = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"],
                            capture_output=True, text=True).stdout.strip()
    dirty = subprocess.run(["git", "-C", str(ROOT), "status", "--porcelain",
                            "--untracked-files=no"],
                           capture_output=True, text=True).stdout.strip()
    end = os.getloadavg()
    report = Path(args.report)
    report.parent.mkdir(parents=True, exist_ok=True)
    report.write_text("\n".join([
        f"# Time against error, {datetime.date.today().isoformat()}", "",
        f"Commit `{commit}`{' (with uncommitted changes)' if dirty else ''}; command: "
        f"`python tools/bench_accuracy.py {' '.join(sys.argv[1:] if argv is None else argv)}`; "
        f"{os.cpu_count()} cores; load average {load[0]:.2f} at start, {end[0]:.2f} at end (other "
        "processes shared the cores: only ratios within this run mean anything).", "",
        f"CSV: [{Path(args.csv).name}]({Path(args.csv).name})"
        + ("." if args.showcase_only else
           f"; plot: [{Path(args.plot).name}]({Path(args.plot).name})."),
        "", "```", copy.getvalue().rstrip(), "```", ""]))
    print(f"report: {report}")
    return code


if __name__ == "__main__":
    sys.exit(main())
