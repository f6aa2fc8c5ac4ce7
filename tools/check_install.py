"""A normal (non-editable) install, used from another folder, with its package folder read-only.

Builds a wheel of this checkout, installs it (``--no-deps``) into a new venv that sees this
interpreter's packages (a ``.pth`` line: the dependencies are not downloaded again), makes the
installed ``raytrace`` folder read-only, and then, as a user who cannot write there (``nobody``
through ``setpriv`` when run as root, since root writes to read-only folders anyway), in an empty
folder with a fresh HOME:

- ``raytrace --version`` is this checkout's version;
- the first ``raytrace render`` says it compiles the kernels, and Numba caches them in the
  user's folder (HOME/.cache/numba: its user-wide cache locator, used when the package's
  ``__pycache__`` is not writable), the meshes in HOME/.cache/raytrace;
- a second render says nothing and loads both caches;
- the image is this checkout's, bit for bit (``raytrace compare`` with zero tolerances).

Takes about half a minute (a wheel build, one compile), so it is a tool and not a test:

    python tools/check_install.py [--keep]
"""

from __future__ import annotations

import argparse
import datetime
import os
import shutil
import site
import stat
import subprocess
import sys
import sysconfig
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SCENE = ROOT / "scenes" / "showcase.yaml"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--keep", action="store_true", help="keep the temporary folder")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="raytrace-install-"))
    os.chmod(tmp, 0o755)
    lines = []

    def say(text):
        print(text, flush=True)
        lines.append(text)

    try:
        wheel_dir, venv = tmp / "wheel", tmp / "venv"
        run([sys.executable, "-m", "pip", "wheel", str(ROOT), "--no-deps", "-q", "-w",
             str(wheel_dir)])
        (wheel,) = wheel_dir.glob("raytrace-*.whl")
        run([sys.executable, "-m", "venv", "--without-pip", str(venv)])
        python = venv / "bin" / "python"
        purelib = Path(subprocess.check_output([str(python), "-c",
                                                "import sysconfig; "
                                                "print(sysconfig.get_paths()['purelib'])"],
                                               text=True).strip())
        (purelib / "_raytrace_deps.pth").write_text("\n".join(_dependency_dirs()) + "\n")
        run([sys.executable, "-m", "pip", "--python", str(python), "install", "--no-deps", "-q",
             str(wheel)])
        package = purelib / "raytrace"
        _read_only(package)
        say(f"installed {wheel.name} into {venv}; {package} made read-only")

        home, work = tmp / "home", tmp / "elsewhere"
        for d in (home, work):
            d.mkdir()
            os.chmod(d, 0o777)
        env = {k: v for k, v in os.environ.items()
               if k not in ("RAYTRACE_CACHE_DIR", "RAYTRACE_NO_CACHE", "XDG_CACHE_HOME",
                            "NUMBA_CACHE_DIR", "PYTHONPATH", "VIRTUAL_ENV")}
        env.update(HOME=str(home), PATH=f"{venv / 'bin'}:{env.get('PATH', '')}")
        as_user = (["setpriv", "--reuid=65534", "--regid=65534", "--clear-groups"] if os.geteuid()
                   == 0 else [])
        if as_user:
            say("running as uid 65534 (nobody): root would write to the read-only folder anyway")

        def raytrace(*a):
            t0 = time.perf_counter()
            p = subprocess.run([*as_user, str(venv / "bin" / "raytrace"), *map(str, a)], cwd=work,
                               env=env, capture_output=True, text=True)
            return p, time.perf_counter() - t0

        where = subprocess.run([*as_user, str(python), "-c",
                                "import raytrace; print(raytrace.__file__)"],
                               cwd=work, env=env, capture_output=True, text=True,
                               check=True).stdout.strip()
        check(Path(where).is_relative_to(package), f"raytrace imported from {where}")
        p, _ = raytrace("--version")
        from raytrace import __version__
        check(p.stdout.strip() == f"raytrace {__version__}", f"--version: {p.stdout.strip()}")

        p, first = raytrace("render", SCENE, "-o", "first.png")
        check(p.returncode == 0, f"first render: exit {p.returncode}")
        check("compiling the render kernels" in p.stderr,
              f"first render ({first:.2f} s), stderr: {p.stderr.strip()}")
        p, second = raytrace("render", SCENE, "-o", "second.png")
        check(p.returncode == 0 and p.stderr == "",
              f"second render ({second:.2f} s), stderr: {p.stderr.strip()!r}")

        in_package = sorted(package.rglob("*.nbi"))
        numba_user = sorted((home / ".cache" / "numba").rglob("*.nbi"))
        meshes = sorted((home / ".cache" / "raytrace" / "meshes").glob("*.mesh"))
        check(not in_package, f"Numba cache files in the package folder: {len(in_package)}")
        check(numba_user, f"Numba cache files in HOME/.cache/numba: {len(numba_user)}")
        check(meshes, f"mesh cache entries in HOME/.cache/raytrace/meshes: {len(meshes)}")

        here = tmp / "checkout.png"
        run([sys.executable, "-m", "raytrace", "render", str(SCENE), "-o", str(here)],
            env_extra={"RAYTRACE_NO_CACHE": "1"})
        p, _ = raytrace("compare", here, work / "second.png", "--fail", "0", "--warn", "0",
                        "--neighbourhood", "0")
        said = p.stdout.strip().splitlines()[-1] if p.stdout.strip() else p.stderr.strip()
        check(p.returncode == 0, f"the installed render against this checkout's (zero tolerances): "
                                 f"{said}")
        say("\n".join(_results))
        ok = all(_passed)
        say("all checks passed" if ok else "SOME CHECKS FAILED")
    finally:
        if args.keep:
            print(f"kept {tmp}")
        else:
            _writable(tmp)
            shutil.rmtree(tmp, ignore_errors=True)
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True,
                            text=True).stdout.strip()
    out = ROOT / "docs" / "benchmarks" / f"{datetime.date.today()}-install.md"
    out.write_text("# A non-editable install with a read-only package folder "
                   f"({datetime.date.today()})\n\n"
                   f"Commit {commit}; `python tools/check_install.py`.\n\n```\n" + "\n".join(lines)
                   + "\n```\n")
    print(f"wrote {out.relative_to(ROOT)}")
    return 0 if ok else 1


_results: list[str] = []
_passed: list[bool] = []


def check(condition, text: str) -> None:
    _passed.append(bool(condition))
    _results.append(f"{'ok  ' if condition else 'FAIL'} {text}")


def run(cmd, env_extra=None):
    env = {**os.environ, **(env_extra or {})}
    subprocess.run(cmd, check=True, env=env, stdout=subprocess.DEVNULL)


def _dependency_dirs() -> list[str]:
    """This interpreter's package folders (where the dependencies are installed)."""
    dirs = [sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"],
            *site.getsitepackages()]
    return list(dict.fromkeys(d for d in dirs if os.path.isdir(d)))


def _read_only(folder: Path) -> None:
    for p in [folder, *folder.rglob("*")]:
        mode = p.stat().st_mode
        p.chmod(mode & ~(stat.S_IWUSR | stat.S_IWGRP | stat.S_IWOTH))


def _writable(folder: Path) -> None:
    for p in [folder, *folder.rglob("*")]:
        try:
            if not p.is_symlink():
                p.chmod(p.stat().st_mode | stat.S_IWUSR)
        except OSError:
            pass


if __name__ == "__main__":
    sys.exit(main())
