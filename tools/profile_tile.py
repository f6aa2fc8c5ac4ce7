"""Where a render's CPU time goes, by function: Embree, the compiled tile and its kernels, Python.

    python tools/profile_tile.py            # bench_speed's 640x480 / 1 spp scene, 1 thread
    python tools/profile_tile.py --size 200 150 16 --threads 2
    python tools/profile_tile.py --report docs/benchmarks/2026-12-17-profile.md
    python tools/profile_tile.py --diffuse --size 200 150 1   # bench_accuracy's diffuse scene

Runs ``perf record`` (Linux perf; without hardware counters, as in most VMs, it samples the CPU
clock) on a worker process that renders bench_speed's scene (tools/bench_speed.py: the bunny on
a floor, a shadowed sun) ``--renders`` times after a warm-up, and prints the share of samples of
each library and of each compiled function while the renders ran. Numba's machine code has no
symbols perf can read, so the worker compiles the kernels afresh (a temporary NUMBA_CACHE_DIR)
and writes /tmp/perf-<pid>.map from the compiled libraries. The shares are of CPU time, which a
busy machine inflates alike for every function; the split is what this tool is for.
"""

from __future__ import annotations

import argparse
import datetime
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

WORKER = r"""
import os, sys, time
sys.path.insert(0, sys.argv[1])
from raytrace import RenderOptions, load_scene, prepare, render
from raytrace import embree4, kernels, texture_kernels
from raytrace.pipeline import tile_kernel
yaml, threads, renders = sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
scene = load_scene(yaml)
prepared = prepare(scene)
render(scene, options=RenderOptions(threads=threads), prepared=prepared)
entries = set()
for module in (tile_kernel, kernels, embree4, texture_kernels):
    for name in dir(module):
        for cres in getattr(getattr(module, name), "overloads", {}).values():
            for fn in cres.library._final_module.functions:
                if not fn.is_declaration:
                    address = cres.library.get_pointer_to_function(fn.name)
                    if address:
                        entries.add((address, fn.name))
entries = sorted(entries)
with open(f"/tmp/perf-{os.getpid()}.map", "w") as f:
    for i, (address, name) in enumerate(entries):
        size = entries[i + 1][0] - address if i + 1 < len(entries) else 1 << 16
        f.write(f"{address:x} {min(size, 1 << 20):x} {name}\n")
print("START", "%.6f" % time.monotonic(), flush=True)
for _ in range(renders):
    render(scene, options=RenderOptions(threads=threads), prepared=prepared)
print("END", "%.6f" % time.monotonic(), flush=True)
"""


def readable(symbol: str) -> str:
    """A Numba symbol's module.function (``_ZN8raytrace8pipeline4tile11render_tileB...`` ->
    pipeline.tile_kernel.render_tile)."""
    if not symbol.startswith("_ZN"):
        return symbol
    parts, rest = [], symbol[3:]
    while rest and rest[0].isdigit():
        digits = len(rest) - len(rest.lstrip("0123456789"))
        n = int(rest[:digits])
        parts.append(rest[digits:digits + n])
        rest = rest[digits + n:]
    return ".".join(parts[1:]) or symbol


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, nargs=3, default=(640, 480, 1), metavar=("W", "H", "SPP"))
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--renders", type=int, default=30)
    ap.add_argument("--mesh", type=Path, default=ROOT / "scenes" / "meshes" / "bunny.obj")
    ap.add_argument("--diffuse", action="store_true",
                    help="bench_accuracy's diffuse scene (a subdivision-6 icosphere on a "
                         "40-wide plane, one shadowed sun) instead of the mesh")
    ap.add_argument("--report", type=Path, help="write the shares as a Markdown report here")
    args = ap.parse_args()
    load = os.getloadavg()
    sys.path.insert(0, str(ROOT / "tools"))
    from bench_speed import bench_scene

    work = Path(tempfile.mkdtemp(prefix="raytrace-profile-"))
    if args.diffuse:
        import yaml as pyyaml

        from raytrace.testing.scenes import showcase_like

        yaml = work / "diffuse.yaml"
        yaml.write_text(pyyaml.safe_dump(showcase_like(*args.size, 6, diffuse_only=True)))
    else:
        yaml = bench_scene(args.mesh, work, *args.size)
    # the JIT kernel: the ahead-of-time module (aot.py) gives perf no function names
    env = dict(os.environ, NUMBA_CACHE_DIR=str(work / "numba"), RAYTRACE_AOT="0")
    data = work / "perf.data"
    command = ["perf", "record", "-q", "-k", "CLOCK_MONOTONIC", "-F", "4000", "-o", str(data), "--",
               sys.executable, "-c", WORKER, str(ROOT), str(yaml), str(args.threads),
               str(args.renders)]
    run = subprocess.run(command, capture_output=True, text=True, env=env, check=False)
    marks = dict(line.split() for line in run.stdout.splitlines()
                 if line.startswith(("START", "END")))
    if run.returncode or "END" not in marks:
        sys.exit(f"perf record failed: {run.stderr.strip().splitlines()[-1:] or run.returncode}")
    window = f"{marks['START']},{marks['END']}"
    fields = ["-F", "ip,sym,dso"]
    script = subprocess.run(["perf", "script", "-i", str(data), "--time", window, *fields],
                            capture_output=True, text=True, check=False).stdout
    by_dso, by_fn = {}, {}
    for line in script.splitlines():
        _, _, line = line.strip().partition(" ")        # "ip symbol (library)"
        if not line:
            continue
        sym, _, dso = line.rpartition(" (")
        dso = os.path.basename(dso.rstrip(")"))
        dso = "compiled (Numba)" if dso.startswith("perf-") or "JIT" in dso else dso
        by_dso[dso] = by_dso.get(dso, 0) + 1
        if dso == "compiled (Numba)":
            name = readable(sym.strip() or "?")
            by_fn[name] = by_fn.get(name, 0) + 1
    total = sum(by_dso.values())
    w, h, spp = args.size
    lines = [f"{w}x{h} / {spp} spp, {args.threads} thread(s), {args.renders} renders, "
             f"{total} samples; load average {load[0]:.2f} at start, "
             f"{os.getloadavg()[0]:.2f} at end"]
    for name, n in sorted(by_dso.items(), key=lambda x: -x[1]):
        if n >= 0.005 * total:
            lines.append(f"  {100 * n / total:5.1f}%  {name}")
    lines.append("compiled functions:")
    for name, n in sorted(by_fn.items(), key=lambda x: -x[1]):
        if n >= 0.005 * total:
            lines.append(f"  {100 * n / total:5.1f}%  {name}")
    print("\n".join(lines))
    if args.report:
        commit = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"],
                                capture_output=True, text=True, check=False).stdout.strip()
        command = "python tools/profile_tile.py " + " ".join(
            a if not a.startswith("/") else f"<{Path(a).name}>" for a in sys.argv[1:])
        header = [f"# Profile, {datetime.date.today().isoformat()}", "",
                  f"Commit `{commit}`; command: `{command}`; {os.cpu_count()} cores. Shares of "
                  "CPU-clock samples (perf record) while the renders ran.", "", "```"]
        args.report.write_text("\n".join(header + lines + ["```", ""]))
        print(f"wrote {args.report}")

if __name__ == "__main__":
    main()
