"""Start-up: whole-process wall time of the everyday commands, against the targets and the code
before the start-up work (issue #14), warm caches, medians of interleaved runs.

    python tools/bench_startup.py [--before b768978] [--repeats 5] [--only TEXT]
                                  [--report PATH | --no-report]

Each command runs as a new process, the way a user runs it: ``raytrace --help``, ``raytrace
compare`` of two 640x480 PNGs, ``raytrace render scenes/showcase.yaml -o x.png``, ``raytrace
info scenes/showcase.yaml`` and, when Mitsuba 3 is installed, ``python -c "import mitsuba;
mitsuba.set_variant('scalar_rgb')"``. "before" is the commit ``--before`` checked out with
``git worktree`` in a temporary folder and imported from there (PYTHONPATH) by this same
interpreter, so both sides use the same dependencies, with Python's bytecode cache on (as for
a user; PYTHONDONTWRITEBYTECODE is dropped from their environment). This checkout also renders
with Numba's JIT kernel (``RAYTRACE_AOT=0``: what a machine without a C compiler gets) and
without the mesh cache.
Caches are warmed first (Numba's kernels for both; this checkout's ahead-of-time kernel, in the
machine's kernel folder as a user has it, built there if missing; its mesh cache in a temporary
RAYTRACE_CACHE_DIR), then every round runs each command once per side, alternating (A, B, A, B,
...), so a change of machine load hits both alike. CPU time (user + system, the child's) is
given beside wall time: on a shared machine it moves less with the load. Also profiles the
render's imports (``python -X importtime``) and its set-up (``--stats``). Writes the dated report
docs/benchmarks/<date>-startup.md (raytrace.testing.benchmarks).
"""

from __future__ import annotations

import argparse
import os
import re
import resource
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
# (name, arguments after ``raytrace``, target seconds or None, extra environment of "after");
# {a} {b} {out} are filled in
COMMANDS = [
    ("raytrace --help", ["--help"], 0.25, {}),
    ("raytrace compare a.png b.png (640x480)", ["compare", "{a}", "{b}"], 0.4, {}),
    (
        "raytrace render scenes/showcase.yaml -o x.png",
        ["render", "scenes/showcase.yaml", "-o", "{out}"],
        0.6,
        {},
    ),
    ("raytrace info scenes/showcase.yaml", ["info", "scenes/showcase.yaml"], None, {}),
    # this checkout only: the JIT kernel instead of the ahead-of-time one, and the mesh cache off
    (
        "render, Numba's JIT kernel (RAYTRACE_AOT=0)",
        ["render", "scenes/showcase.yaml", "-o", "{out}"],
        None,
        {"RAYTRACE_AOT": "0"},
    ),
    (
        "render --no-cache",
        ["render", "scenes/showcase.yaml", "-o", "{out}", "--no-cache"],
        None,
        {},
    ),
]
AFTER_ONLY = ("--no-cache", "python -c", "RAYTRACE_AOT")
MITSUBA = "import mitsuba; mitsuba.set_variant('scalar_rgb')"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--before", default=BEFORE, help=f"the commit to compare with (default {BEFORE})"
    )
    ap.add_argument("--repeats", type=int, default=5, help="interleaved rounds (default 5)")
    ap.add_argument(
        "--only",
        metavar="TEXT",
        help="time only the commands whose name contains TEXT (e.g. compare); the render's "
        "profiles are left out unless it is one of them",
    )
    benchmarks.add_report_option(ap, "startup")
    args = ap.parse_args()

    tmp = Path(tempfile.mkdtemp(prefix="raytrace-startup-"))
    before_tree = tmp / "before"
    subprocess.run(
        ["git", "worktree", "add", "--detach", "-q", str(before_tree), args.before],
        cwd=ROOT,
        check=True,
    )
    try:
        with benchmarks.recording(
            "startup", "Start-up times", args.report, enabled=not args.no_report
        ) as report:
            run(args, tmp, before_tree, report)
        return 0
    finally:
        subprocess.run(["git", "worktree", "remove", "--force", str(before_tree)], cwd=ROOT)
        shutil.rmtree(tmp, ignore_errors=True)


def timed(cmd, **kwargs) -> tuple[float, float, subprocess.CompletedProcess]:
    """(wall seconds, CPU seconds of the child, the process)."""
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    p = subprocess.run(cmd, capture_output=True, **kwargs)
    wall = time.perf_counter() - t0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime), p


def run(args, tmp: Path, before_tree: Path, report) -> None:
    sys.path.insert(0, str(ROOT))
    from raytrace.pipeline import aot

    a, b = tmp / "a.png", tmp / "b.png"
    _pngs(a, b)
    # Python's default bytecode cache (.pyc written at the first import, as for a user), even
    # where the environment turns it off: else every run compiles the package's modules again
    base = {
        k: v
        for k, v in os.environ.items()
        if k not in ("PYTHONPATH", "RAYTRACE_NO_CACHE", "RAYTRACE_AOT", "PYTHONDONTWRITEBYTECODE")
    }
    if os.environ.get("PYTHONDONTWRITEBYTECODE"):
        print(
            "PYTHONDONTWRITEBYTECODE is set here; unset for the timed processes (Python's default)"
        )
    finder = _editable_finder()
    install = (
        f"this venv's editable install is setuptools' import finder ({finder}), run by every "
        "process of both sides (~40 ms): an install made before pyproject.toml's package-dir; "
        "`pip install -e .` makes it a path entry"
        if finder
        else "this venv's install of raytrace runs no import finder at start-up (both sides)"
    )
    print(install)
    report.add_section("Install", install + ".")
    sides = {
        "before": {**base, "PYTHONPATH": str(before_tree)},
        "after": {
            **base,
            "PYTHONPATH": str(ROOT),
            "RAYTRACE_CACHE_DIR": str(tmp / "cache"),
            "RAYTRACE_KERNEL_DIR": str(aot.kernel_dir()),
        },
    }
    cwd = {"before": before_tree, "after": ROOT}  # each side runs in its own checkout
    for name, env in sides.items():
        where = subprocess.run(
            [sys.executable, "-c", "import raytrace; print(raytrace.__file__)"],
            env=env,
            cwd=cwd[name],
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
        assert Path(where).resolve().is_relative_to(cwd[name].resolve()), (name, where)
    # raytrace.cli.main (this layout) or raytrace.cli's main (the layout before issue 17)
    entry = (
        "import sys\ntry:\n    from raytrace.cli.main import main\n"
        "except ImportError:\n    from raytrace.cli import main\nsys.exit(main())"
    )
    commands = [
        (
            n,
            [sys.executable, "-c", entry, *[x.format(a=a, b=b, out=tmp / "x.png") for x in argv]],
            target,
            extra,
        )
        for n, argv, target, extra in COMMANDS
    ]
    if _has_mitsuba():
        commands.append((f'python -c "{MITSUBA}"', [sys.executable, "-c", MITSUBA], None, {}))
    render_cmd = commands[2][1]
    if args.only:
        commands = [c for c in commands if args.only in c[0]]

    def pairs():
        for n, cmd, _, extra in commands:
            for s, env in sides.items():
                if s == "before" and any(tag in n for tag in AFTER_ONLY):
                    continue
                yield n, s, cmd, ({**env, **extra} if s == "after" else env)

    # warm: Numba's kernels (compiled on a first run), the ahead-of-time kernel, the mesh cache
    for _, s, cmd, env in pairs():
        for _ in range(2):
            subprocess.run(cmd, cwd=cwd[s], env=env, capture_output=True)

    print(
        f"{args.repeats} interleaved rounds; load average "
        f"{' '.join(f'{x:.2f}' for x in os.getloadavg())} at the start"
    )
    times = {(n, s): [] for n, _, _, _ in commands for s in sides}
    cpu = {(n, s): [] for n, _, _, _ in commands for s in sides}
    for _ in range(args.repeats):
        for n, s, cmd, env in pairs():
            wall, used, p = timed(cmd, cwd=cwd[s], env=env)
            times[n, s].append(wall)
            cpu[n, s].append(used)
            ok = p.returncode in (0, 1) if "compare" in n else p.returncode == 0
            assert ok, (n, s, p.stderr.decode()[-500:])
            assert "compiling" not in p.stderr.decode() and "building" not in p.stderr.decode(), (
                n,
                s,
            )
    print(f"load average {' '.join(f'{x:.2f}' for x in os.getloadavg())} at the end")

    table = [
        f"Whole-process time in seconds, medians of {args.repeats} interleaved runs (min–max), "
        f"warm caches; before: {args.before}.",
        "",
        "| command | before, wall | after, wall | after / before | target | before, CPU "
        "| after, CPU |",
        "|---|---|---|---|---|---|---|",
    ]
    for n, _, target, _ in commands:
        after, bef = times[n, "after"], times[n, "before"]
        m_after = statistics.median(after)
        cells = [
            n,
            _fmt(bef) if bef else "–",
            _fmt(after),
            f"{m_after / statistics.median(bef):.2f}" if bef else "–",
            "–" if target is None else f"≤ {target} s: {'met' if m_after <= target else 'NOT met'}",
            f"{statistics.median(cpu[n, 'before']):.3f}" if bef else "–",
            f"{statistics.median(cpu[n, 'after']):.3f}",
        ]
        table.append("| " + " | ".join(cells) + " |")
        print(" | ".join(cells))
    report.add_section("Summary", "\n".join(table))

    if not any(cmd == render_cmd for _, cmd, _, _ in commands):
        return
    print(
        "\nWhere the render's time goes: `raytrace render scenes/showcase.yaml -o x.png --stats`, "
        "one run each:"
    )
    for s in sides:
        stats = subprocess.run(
            [*render_cmd, "--stats"],
            cwd=cwd[s],
            env=sides[s],
            capture_output=True,
            text=True,
            check=True,
        ).stdout
        print(f"{s}:")
        for ln in stats.splitlines():
            if ln.startswith(("ray path", "set-up", "wall", "mesh cache")):
                print("  " + ln)
    print(
        "\nImports of the render over 10 ms, after (`python -X importtime`, cumulative, top "
        "level only):"
    )
    for line in _importtime(render_cmd, sides["after"]):
        print("  " + line)


def _fmt(ts: list[float]) -> str:
    return f"{statistics.median(ts):.3f} ({min(ts):.3f}–{max(ts):.3f})"


def _importtime(cmd: list[str], env: dict) -> list[str]:
    p = subprocess.run(
        [cmd[0], "-X", "importtime", *cmd[1:]], cwd=ROOT, env=env, capture_output=True, text=True
    )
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


def _editable_finder() -> str | None:
    """The file of setuptools' editable-install finder for raytrace in this interpreter's
    site-packages, if there is one."""
    import site
    import sysconfig

    folders = {sysconfig.get_paths()["purelib"], *site.getsitepackages()}
    for folder in map(Path, folders):
        for path in sorted(folder.glob("__editable___raytrace_*_finder.py")):
            return str(path)
    return None


def _has_mitsuba() -> bool:
    import importlib.util

    return importlib.util.find_spec("mitsuba") is not None


if __name__ == "__main__":
    sys.exit(main())
