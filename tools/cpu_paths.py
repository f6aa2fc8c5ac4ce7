"""Do the tests and the regression references hold on other x86-64 CPUs? Emulated here.

NumPy picks its SIMD loops at run time (float32 ``power``, ``einsum`` sums, ...) and Numba
compiles for the host CPU, so a suite that passes on this machine may fail on another (the
second_difference kernel test did: NumPy's AVX-512 ``power`` differs from the kernel's scalar
``powf`` by 1-2 ulp). This runs, each in a fresh process with its own Numba cache:

- ``native``: this CPU as it is;
- ``x86-64-v3``: NumPy's AVX-512 loops switched off (``NPY_DISABLE_CPU_FEATURES``) and Numba
  compiling for AMD Zen 3 (``NUMBA_CPU_NAME=znver3``: AVX2, no AVX-512), as on an AMD EPYC;
- ``x86-64-v2``: NumPy's baseline loops only (SSE4.2) and Numba for ``x86-64-v2``.

For each it prints how far every scene's render is from its reference against the comparison
thresholds (raytrace.config, "Image comparison"), and with ``--suite`` runs the test suite too.
Embree picks its own ISA at run time; that part is not emulated. Writes
docs/benchmarks/<date>-cpu-paths.md.

    python tools/cpu_paths.py [--suite]
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

from raytrace.testing import benchmarks

ROOT = Path(__file__).resolve().parent.parent

PATHS = {
    "native": {},
    "x86-64-v3": {"NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512_ICL AVX512_SPR",
                  "NUMBA_CPU_NAME": "znver3"},
    "x86-64-v2": {"NPY_DISABLE_CPU_FEATURES": "X86_V3 X86_V4 AVX512_ICL AVX512_SPR",
                  "NUMBA_CPU_NAME": "x86-64-v2"},
}

CHILD = r"""
import json, sys
import numpy as np
from raytrace.testing.suite import reference_path, scene_files
from raytrace import config
from raytrace.io.compare import Tolerance, compare_images
from raytrace.io.images import read_image
from raytrace.pipeline.adaptive import second_difference, second_difference_reference
from raytrace import load_scene
from raytrace.testing import reference_scene, render_reference
from numpy._core._multiarray_umath import __cpu_features__ as features
rows = []
for p in scene_files():
    c = compare_images(read_image(reference_path(p)),
                       render_reference(reference_scene(load_scene(p))), Tolerance())
    rows.append([p.stem, c.max_error, c.fail_fraction_percent, c.neighbourhood_max, c.verdict])
im = np.random.default_rng(7).normal(0.5, 0.6, (64, 64, 3)).astype(np.float32)
got, ref = second_difference(im), second_difference_reference(im)
print(json.dumps({"scenes": rows, "sd_max_abs": float(np.abs(got - ref).max()),
                  "sd_differ": int((got != ref).sum()), "sd_total": int(got.size),
                  "numpy_v4": bool(features.get("X86_V4"))}))
"""


def run_path(name: str, env_extra: dict, suite: bool, tmp: Path) -> dict:
    env = {**os.environ, **env_extra, "NUMBA_CACHE_DIR": str(tmp / f"numba-{name}"),
           "RAYTRACE_CACHE_DIR": str(tmp / f"raytrace-{name}")}
    out = subprocess.run([sys.executable, "-c", CHILD], cwd=ROOT, env=env, capture_output=True,
                         text=True, check=True)
    result = json.loads(out.stdout.strip().splitlines()[-1])
    if suite:
        proc = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider"],
                              cwd=ROOT, env=env, capture_output=True, text=True)
        result["suite"] = (proc.stdout.strip().splitlines()[-1] if proc.stdout.strip()
                           else proc.stderr[-300:])
    return result


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--suite", action="store_true", help="also run the test suite on each path")
    args = ap.parse_args()
    from raytrace import config

    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True,
                            text=True).stdout.strip()
    lines = [f"# Tests and references on emulated CPU paths ({datetime.date.today()})", "",
             f"Commit {commit}; `python tools/cpu_paths.py{' --suite' if args.suite else ''}` on "
             f"this machine ({(benchmarks.cpu_model() or 'unknown CPU')}). Thresholds: a channel "
             f"off by more than {config.COMPARE_FAIL} on more than {config.COMPARE_FAIL_PERCENT}% "
             "of pixels, or a 3x3 "
             f"mean over {config.COMPARE_NEIGHBOURHOOD}, fails.", ""]
    with tempfile.TemporaryDirectory() as tmp:
        for name, env in PATHS.items():
            r = run_path(name, env, args.suite, Path(tmp))
            section = [f"## {name} ({', '.join(f'{k}={v}' for k, v in env.items()) or 'as is'})",
                       "",
                       f"NumPy's AVX-512 loops on: {r['numpy_v4']}. second_difference kernel "
                       f"against its NumPy reference: {r['sd_differ']} of {r['sd_total']} values "
                       f"differ, by at most {r['sd_max_abs']:.2e}.", "",
                       "| scene | max error | pixels over fail % | 3x3 mean max | verdict |",
                       "|---|---|---|---|---|"]
            section += [f"| {s} | {m:.5f} | {f:.3f} | {n:.6f} | {v} |"
                        for s, m, f, n, v in r["scenes"]]
            if args.suite:
                section += ["", f"Suite: {r['suite']}"]
            print("\n".join(section), flush=True)
            lines += section + [""]
    out = ROOT / "docs" / "benchmarks" / f"{datetime.date.today()}-cpu-paths.md"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("\n".join(lines))
    print(f"wrote {out.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
