"""Start-up: whole-process wall time of the everyday commands, against the targets and the code
before the start-up work (issue #14), warm caches, medians of interleaved runs.

    python tools/bench_startup.py [--before b768978] [--repeats 5]

Each command runs as a new process, the way a user runs it: ``raytrace --help``, ``raytrace
compare`` of two 640x480 PNGs, ``raytrace render scenes/showcase.yaml -o x.png``, ``raytrace
info scenes/showcase.yaml`` and, when Mitsuba 3 is installed, ``python -c "import mitsuba;
mitsuba.set_variant('scalar_rgb')"``. "before" is the commit ``--before`` checked out with
``git worktree`` in a temporary folder and imported from there (PYTHONPATH) by this same
interpreter, so both sides use the same dependencies. Caches are warmed first (Numba's kernels
for both; this checkout's mesh cache in a temporary RAYTRACE_CACHE_DIR), then every round runs
each command once per side, alternating (A, B, A, B, ...), so a change of machine load hits
both alike. Also profiles the render's imports (``python -X importtime``) and its set-up
(``--stats``). Writes docs/benchmarks/<date>-startup.md.
"""

from __future__ import annotations

import argparse
import datetime
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from raytrace.testing import benchmarks

ROOT = Path(__file__).resolve().parent.parent
BEFORE = "b768978"
# (name, arguments after ``raytrace``, target seconds or None); {a} {b} {out} are filled in
COMMANDS = [
    ("raytrace --help", ["--help"], 0.25),
    ("raytrace compare a.png b.png (640x480)", ["compare", "{a}", "{b}"], 0.4),
    ("raytrace render scenes/showcase.yaml -o x.png",
     ["render", "scenes/showcase.yaml", "-o", "{out}"], 0.6),
    ("raytrace info scenes/showcase.yaml", ["info", "scenes/showcase.yaml"], None),
    # this checkout only: what the mesh cache saves
    ("raytrace render scenes/showcase.yaml -o x.png --no-cache",
     ["render", "scenes/showcase.yaml", "-o", "{out}", "--no-cache"], None),
]
AFTER_ONLY = ("--no-cache", "python -c")
MITSUBA = "import mitsuba; mitsuba.set_variant('scalar_rgb')"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--before", default=BEFORE,
                    help=f"the commit to compare with (default {BEFORE})")
    ap.add_argument("--repeats", type=int, default=5, help="interleaved rounds (default 5)")
    args = ap.parse_args()

    tmp = Path(tempfile.mkdtemp(prefix="raytrace-startup-"))
    before_tree = tmp / "before"
    subprocess.run(["git", "worktree", "add", "--detach", "-q", str(before_tree), args.before],
                   cwd=ROOT, check=True)
    try:
        return run(args, tmp, before_tree)
    finally:
        subprocess.run(["git", "worktree", "remove", "--force", str(before_tree)], cwd=ROOT)
        shutil.rmtree(tmp, ignore_errors=True)


def run(args, tmp: Path, before_tree: Path) -> int:
    a, b = tmp / "a.png", tmp / "b.png"
    _pngs(a, b)
    base = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "RAYTRACE_NO_CACHE")}
    sides = {
        "before": {**base, "PYTHONPATH": str(before_tree)},
        "after": {**base, "PYTHONPATH": str(ROOT), "RAYTRACE_CACHE_DIR": str(tmp / "cache")},
    }
    cwd = {"before": before_tree, "after": ROOT}          # each side runs in its own checkout
    for name, env in sides.items():
        where = subprocess.run([sys.executable, "-c", "import raytrace; print(raytrace.__file__)"],
                               env=env, cwd=cwd[name], capture_output=True, text=True,
                               check=True).stdout.strip()
        assert Path(where).resolve().is_relative_to(cwd[name].resolve()), (name, where)
    commands = [(n,
                 [sys.executable, "-c",
                  "import sys; from raytrace.cli.main import main; sys.exit(main())",
                     *[x.format(a=a, b=b, out=tmp / "x.png") for x in argv]], target)
                for n, argv, target in COMMANDS]
    if _has_mitsuba():
        commands.append((f'python -c "{MITSUBA}"', [sys.executable, "-c", MITSUBA], None))

    # warm: Numba's kernels (compiled on a first run) and this checkout's mesh cache
    for n, cmd, _ in commands:
        for s, env in sides.items():
            if s == "before" and any(tag in n for tag in AFTER_ONLY):
                continue
            for _ in range(2):
                subprocess.run(cmd, cwd=cwd[s], env=env, capture_output=True)

    load = os.getloadavg()
    times = {(n, s): [] for n, _, _ in commands for s in sides}
    for _ in range(args.repeats):
        for n, cmd, _ in commands:
            for s, env in sides.items():
                if s == "before" and any(tag in n for tag in AFTER_ONLY):
                    continue
                t0 = time.perf_counter()
                p = subprocess.run(cmd, cwd=cwd[s], env=env, capture_output=True)
                times[n, s].append(time.perf_counter() - t0)
                ok = p.returncode in (0, 1) if "compare" in n else p.returncode == 0
                assert ok, (n, s, p.stderr.decode()[-500:])
    load_after = os.getloadavg()

    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True,
                            text=True).stdout.strip()
    # a report of an earlier run (docs/benchmarks/) is not a change of the code measured
    dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", "--", ".",
                            ":!docs/benchmarks"], cwd=ROOT, capture_output=True,
                           text=True).stdout.strip()
    lines = [f"# Start-up times ({datetime.date.today()})", "",
             f"After: commit {commit}{' (with uncommitted changes)' if dirty else ''}; before: "
             f"{args.before}. `python tools/bench_startup.py --repeats {args.repeats}` on "
             f"{(benchmarks.cpu_model() or 'unknown CPU')}, {os.cpu_count()} cores; load average "
             f"{load[0]:.2f} at the start, {load_after[0]:.2f} at the end. Whole-process wall time "
             f"in seconds, the median of {args.repeats} interleaved runs (min and max in "
             "brackets), warm caches.",
             "",
             "| command | before | after | after / before | target |",
             "|---|---|---|---|---|"]
    for n, _, target in commands:
        after = times[n, "after"]
        bef = times[n, "before"]
        m_after = statistics.median(after)
        cells = [n, _fmt(bef) if bef else "–", _fmt(after),
                 f"{m_after / statistics.median(bef):.2f}" if bef else "–",
                 "–" if target is None else f"≤ {target} s: "
                                            f"{'met' if m_after <= target else 'NOT met'}"]
        lines.append("| " + " | ".join(cells) + " |")

    render_cmd = commands[2][1]
    lines += ["", "## Where the render's time goes", "",
              "`raytrace render scenes/showcase.yaml -o x.png --stats`, set-up and wall times (one "
              "run each):", ""]
    for s in sides:
        stats = subprocess.run([*render_cmd, "--stats"], cwd=cwd[s], env=sides[s],
                               capture_output=True, text=True, check=True).stdout
        lines += [f"{s}:", "", "```"]
        lines += [ln for ln in stats.splitlines() if ln.startswith(("set-up", "wall",
                                                                    "mesh cache"))] + ["```", ""]
    lines += ["Imports of the render over 10 ms, after (`python -X importtime`, cumulative, top "
              "level only; numba.np.arraymath is imported by Numba's first dispatch, and imports "
              "scipy.linalg for its "
              "BLAS check):", "", "```"]
    lines += _importtime(render_cmd, sides["after"]) + ["```", ""]

    text = "\n".join(lines)
    print(text)
    out = ROOT / "docs" / "benchmarks" / f"{datetime.date.today()}-startup.md"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text)
    print(f"wrote {out.relative_to(ROOT)}")
    return 0


def _fmt(ts: list[float]) -> str:
    return f"{statistics.median(ts):.3f} ({min(ts):.3f}–{max(ts):.3f})"


def _importtime(cmd: list[str], env: dict) -> list[str]:
    p = subprocess.run([cmd[0], "-X", "importtime", *cmd[1:]], cwd=ROOT, env=env,
                       capture_output=True, text=True)
    rows = []
    for line in p.stderr.splitlines():
        m = re.match(r"import time:\s+(\d+) \|\s+(\d+) \| ( *)(\S+)", line)
        if m and not m.group(3) and int(m.group(2)) > 10_000:
            rows.append((int(m.group(2)), m.group(4)))
    return [f"{us / 1e6:6.3f} s  {name}" for us, name in sorted(rows, reverse=True)]


def _pngs(a: Path, b: Path) -> None:
    import numpy as np

    from raytrace.io.images import write_image

    rng = np.random.default_rng(1)
    y, x = np.mgrid[0:480, 0:640] / np.array([480.0, 640.0])[:, None, None]
    image = np.stack([x, y, 0.5 * (x + y)], axis=-1).astype(np.float32)
    write_image(a, image)
    write_image(b, np.clip(image + rng.normal(0, 0.002, image.shape), 0, 1).astype(np.float32))


def _has_mitsuba() -> bool:
    import importlib.util

    return importlib.util.find_spec("mitsuba") is not None


if __name__ == "__main__":
    sys.exit(main())
