"""Start-up: each command imports only what it uses, the public names stay where they were,
``raytrace --version``, and the first render's one-line compile notice (raytrace/warmup.py)."""

from __future__ import annotations

import argparse
import importlib
import importlib.metadata
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import raytrace
from raytrace.cli import main as cli
from raytrace.pipeline import aot

ROOT = Path(__file__).resolve().parent.parent
HEAVY = ("trimesh", "scipy", "numba", "llvmlite", "embreex", "dask", "distributed")

# Run a command in a fresh interpreter, then print the heavy modules it imported.
PROBE = r"""
import json, sys
argv = json.loads(sys.argv[1])
if argv is None:
    import raytrace
else:
    from raytrace.cli.main import main
    try:
        code = main(argv)
    except SystemExit as exc:
        code = exc.code
    assert code in (0, None, 1), code
print(json.dumps(sorted(m for m in json.loads(sys.argv[2]) if m in sys.modules)))
"""


def imported_by(argv, tmp_path, names=HEAVY, **env) -> set[str]:
    """Which of ``names`` a fresh interpreter has imported after running ``argv``."""
    out = subprocess.run([sys.executable, "-c", PROBE, json.dumps(argv), json.dumps(names)],
                         capture_output=True, text=True, cwd=tmp_path, env={**os.environ, **env},
                         check=True)
    return set(json.loads(out.stdout.strip().splitlines()[-1]))


@pytest.fixture(scope="module")
def pngs(tmp_path_factory):
    from raytrace.io.images import write_image

    folder = tmp_path_factory.mktemp("pngs")
    ramp = np.linspace(0, 1, 64 * 48 * 3, dtype=np.float32).reshape(48, 64, 3)
    write_image(folder / "a.png", ramp)
    write_image(folder / "b.png", ramp * 0.99)
    return folder / "a.png", folder / "b.png"


def test_import_help_version_and_compare_load_nothing_heavy(tmp_path, pngs):
    assert imported_by(None, tmp_path) == set()
    assert imported_by(["--help"], tmp_path) == set()
    assert imported_by(["--version"], tmp_path) == set()
    assert imported_by(["compare", str(pngs[0]), str(pngs[1])], tmp_path) == set()
    assert imported_by(["compare", "--help"], tmp_path) == set()


# Run ``raytrace ARGS`` as the process's command (main() with sys.argv, as the console script
# does), then print which of the modules named in the environment it imported.
COMMAND_PROBE = r"""
import atexit, json, os, sys
names = json.loads(os.environ["PROBE_NAMES"])
atexit.register(lambda: print(json.dumps(sorted(m for m in sys.modules
                                                if m in names or m.startswith("__editable__")))))
from raytrace.cli.main import main
sys.argv[0] = "raytrace"
sys.exit(main())
"""


def test_help_and_compare_import_no_logging_pathlib_or_editable_finder(tmp_path, pngs):
    """--help and compare run as commands never import logging (cli/main.py's handler waits for
    its first import) or pathlib (io/ uses os.path), and an editable install is a path entry in
    a .pth file (pyproject.toml's package-dir), not setuptools' import finder, which imports
    pathlib, urllib.parse and ipaddress in every process of the venv. (A venv whose editable
    install predates package-dir still has the finder until ``pip install -e .`` is run again:
    there only the finder's own imports are allowed.)"""
    names = ["logging", "pathlib", "urllib.parse", "ipaddress", "traceback"]
    env = {**os.environ, "PROBE_NAMES": json.dumps(names),
           "RAYTRACE_CACHE_DIR": str(tmp_path / "cache")}
    for args in (["--help"], ["compare", *map(str, pngs)], ["compare", "--help"]):
        p = subprocess.run([sys.executable, "-c", COMMAND_PROBE, *args], capture_output=True,
                           text=True, cwd=tmp_path, env=env)
        assert p.returncode in (0, 1), (args, p.stderr)
        seen = set(json.loads(p.stdout.splitlines()[-1]))
        finder = {m for m in seen if m.startswith("__editable__")}
        if finder:
            seen -= finder | {"pathlib", "urllib.parse", "ipaddress"}
        assert seen == set(), args


def test_a_warning_after_a_command_that_did_not_import_logging_is_formatted(tmp_path, pngs):
    """cli/main.py: the handler ("raytrace: warning: ...") is added when logging is first
    imported, on any thread, after the command started without it: here by write_image's
    half-float clamp, which imports logging only when it warns."""
    code = (
        "import sys, threading\n"
        "import numpy as np\n"
        "from raytrace.cli.main import main\n"
        "assert main(['compare', sys.argv[1], sys.argv[2]]) == 1\n"
        "assert 'logging' not in sys.modules\n"
        "from raytrace.io.images import write_image\n"
        "t = threading.Thread(target=write_image,\n"
        "                     args=(sys.argv[3], np.full((2, 3, 3), 1e6, np.float32)))\n"
        "t.start(); t.join()\n"
        "import logging\n"
        "logging.getLogger('raytrace.child').info('%d more', 2)\n"
        "assert logging.__spec__.loader.get_filename('logging') == logging.__file__\n"
    )
    exr = tmp_path / "over.exr"
    p = subprocess.run([sys.executable, "-c", code, *map(str, pngs), str(exr)],
                       capture_output=True, text=True, cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert p.stderr.splitlines() == [
        f"raytrace: warning: {exr}: 18 values beyond the half-float range (±65504) clamped; "
        "use --float to keep them", "raytrace: info: 2 more"], p.stderr


def test_help_takes_the_terminals_width_without_shutil(tmp_path, pngs):
    """cli/main.py's _Parser: argparse's own formatter imports shutil for the width (4-6 ms of
    every command); this one reads $COLUMNS or the terminal as shutil.get_terminal_size does."""
    code = ("import sys\nfrom raytrace.cli.main import main\nmain(sys.argv[1:])\n"
            "print('shutil' in sys.modules)\n")
    out = subprocess.run([sys.executable, "-c", code, "compare", *map(str, pngs)],
                         capture_output=True, text=True, cwd=tmp_path).stdout
    assert out.splitlines()[-1] == "False", out
    for columns in (60, 120):
        text = subprocess.run([sys.executable, "-m", "raytrace", "render", "--help"],
                              capture_output=True, text=True, check=True,
                              env={**os.environ, "COLUMNS": str(columns)}).stdout
        widest = max(map(len, text.splitlines()))
        assert columns - 12 <= widest <= columns - 2, (columns, widest)


def test_a_render_from_the_cache_needs_no_trimesh_and_no_dask(tmp_path):
    scene = str(ROOT / "scenes" / "showcase.yaml")
    args = ["render", scene, "-o", str(tmp_path / "o.png"), "--width", "32", "--height", "24"]
    env = {"RAYTRACE_CACHE_DIR": str(tmp_path / "cache")}
    first = imported_by(args, tmp_path, **env)
    assert "trimesh" in first and not first & {"dask", "distributed"}     # a miss parses the file
    # the scene's packed geometry from the cache: no mesh is read or built (no geometry module)
    second = imported_by(args, tmp_path, names=(*HEAVY, "raytrace.geometry", "_hashlib"), **env)
    assert "raytrace.geometry" not in second
    assert "_hashlib" not in second                  # OpenSSL's libcrypto: io/digest.py
    assert not second & {"trimesh", "dask", "distributed"}
    # the tile kernel ahead of time (aot.py) needs neither Numba nor embreex's Python API; the
    # JIT kernel (RAYTRACE_AOT=0, or no C compiler to build the module) imports Numba
    if aot.kernel(build_missing=False) is not None:
        assert second == set()
        # adaptive.py compiles its contrast kernel at the first contrast it measures, so an
        # adaptive render of 1 spp (the centre pass only) loads no Numba either
        assert imported_by([*args, "--adaptive", "--samples", "1"], tmp_path, **env) == set()
    else:
        assert "numba" in second
    jit = imported_by(args, tmp_path, RAYTRACE_AOT="0", **env)
    assert "numba" in jit and not jit & {"trimesh", "embreex", "dask", "distributed"}
    assert imported_by(["info", scene], tmp_path, **env) <= jit
    assert "trimesh" in imported_by([*args, "--no-cache"], tmp_path, **env)


def test_the_digests_without_hashlib_are_hashlibs():
    """io/digest.py's BLAKE2b and SHA-256 (the cache keys, the kernel's machine key) give
    hashlib's digests, for empty, short and multi-block inputs and keyed sizes."""
    import hashlib

    from raytrace.io import digest

    for data in (b"", b"abc", bytes(range(256)) * 41):
        assert digest.sha256(data).hexdigest() == hashlib.sha256(data).hexdigest()
        for size in (16, 32, 64):
            assert (digest.blake2b(data, digest_size=size).hexdigest()
                    == hashlib.blake2b(data, digest_size=size).hexdigest())
    assert digest.sha256(b"abc").hexdigest().startswith("ba7816bf8f01cfea")   # FIPS 180-2


def test_the_public_names_stay_where_they_were():
    """raytrace.render and raytrace.turntable are the functions, and no module of those names
    hides behind them: the modules are raytrace.pipeline.render and raytrace.turntables.orbit."""
    code = ("import raytrace, inspect, importlib, sys\n"
            "from raytrace import (InputError, RenderOptions, SceneError, load_scene, prepare, "
            "render,\n                      turntable)\n"
            "assert raytrace.render is render and inspect.isfunction(render), raytrace.render\n"
            "assert raytrace.turntable is turntable and turntable.__module__ == "
            "'raytrace.turntables.orbit'\nassert "
            "importlib.import_module('raytrace.pipeline.render').render is render\nassert "
            "importlib.import_module('raytrace.pipeline.options').RenderOptions is "
            "RenderOptions\nassert raytrace.prepare is prepare and SceneError is "
            "InputError\nassert 'raytrace.render' not in sys.modules and 'raytrace.turntable' not "
            "in sys.modules\nassert raytrace.RenderOptions().tile_rays > 0 and raytrace.load_scene "
            "is load_scene\n"
            "assert set(raytrace.__all__) <= set(dir(raytrace))\n")
    subprocess.run([sys.executable, "-c", code], check=True)
    assert raytrace.render is importlib.import_module("raytrace.pipeline.render").render
    with pytest.raises(AttributeError):
        raytrace.no_such_name  # noqa: B018 - the attribute access is what must raise
    with pytest.raises(ModuleNotFoundError):
        importlib.import_module("raytrace.render")


def test_version_is_the_package_metadata():
    out = subprocess.run([sys.executable, "-m", "raytrace", "--version"], capture_output=True,
                         text=True, check=True)
    assert out.stdout.strip() == f"raytrace {raytrace.__version__}"
    assert raytrace.__version__ == importlib.metadata.version("raytrace")


def test_the_command_list_matches_the_commands():
    """cli.COMMAND_HELP (what ``raytrace --help`` shows without importing) is each module's own."""

    class Recorder:
        def __init__(self):
            self.seen = {}

        def add_parser(self, name, **kwargs):
            self.seen[name] = kwargs.get("help")
            return argparse.ArgumentParser(prog=name)

    assert set(cli.COMMAND_HELP) <= set(cli.COMMAND_MODULES)
    for module, (name, help_text) in cli.COMMAND_HELP.items():
        rec = Recorder()
        importlib.import_module(module).add_command(rec)
        assert rec.seen == {name: help_text}, module
    # and every command still parses its own flags
    for name, _ in cli.COMMAND_HELP.values():
        with pytest.raises(SystemExit) as exc:
            cli.main([name, "--help"])
        assert exc.value.code == 0


def test_a_render_that_compiles_says_so_once_and_one_that_loads_says_nothing(capsys):
    """The JIT path's notice (pipeline/warmup.py), in process: a render during which Numba
    compiles (here a function never compiled before, as on a machine with a cold cache) prints
    the one line; the same render again, now compiled, prints nothing. A real cold compile of
    the kernels takes 15-30 s on this machine; the notice's end-to-end run on the default
    (ahead-of-time) path is tests/test_aot.py's first build."""
    import re

    import numba

    from raytrace.pipeline import fused, render, warmup

    # the two entry points a render goes through carry the hook
    assert render.render.__wrapped__ and fused.preload_fused_kernel.__wrapped__

    kernel = numba.njit(cache=False)(lambda x: x * 3 + 1)   # new code: Numba must compile it
    compiled_now = warmup.announce_compilation(lambda x: kernel(x))
    assert compiled_now(2) == 7
    first = capsys.readouterr().err
    assert re.fullmatch(r"raytrace: compiling the render kernels for this machine \(once\) \.\.\. "
                        r"done in \d+\.\d s\n", first), first
    assert compiled_now(5) == 16 and capsys.readouterr().err == ""
    # a function that compiles nothing says nothing, even on its first call
    assert warmup.announce_compilation(lambda: 1)() == 1 and capsys.readouterr().err == ""


@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="counts threads in /proc")
def test_a_command_loads_numpy_with_one_blas_thread_and_leaves_the_environment_alone():
    """cli/main.py: NumPy's OpenBLAS starts no threads of its own in a command (they would spin
    beside the render's), and the variable that says so is gone before any child process."""
    code = (
        "import os, sys\n"
        "from raytrace.cli.main import main\n"
        "try:\n    main(['compare', '--help'])\nexcept SystemExit:\n    pass\n"
        "assert 'numpy' in sys.modules\n"
        "print('OPENBLAS_NUM_THREADS' in os.environ, len(os.listdir('/proc/self/task')))\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_NUM_THREADS"}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                         check=True).stdout.split()[-2:]
    assert out == ["False", "1"], out


def test_the_notice_survives_a_look_up_of_numba_before_its_import():
    """A render that first looks Numba up without importing it (aot.machine_key reads its
    version) and then falls back to the JIT (no C compiler) still announces the compile."""
    code = (
        "import importlib.util, sys\n"
        "from raytrace.pipeline import warmup\n"
        "assert 'numba' not in sys.modules\n"
        "warmup._listen()\n"
        "assert importlib.util.find_spec('numba') is not None and 'numba' not in sys.modules\n"
        "import numba\n"
        "kernel = numba.njit(cache=False)(lambda x: x + 1)\n"
        "assert warmup.announce_compilation(lambda: kernel(1))() == 2\n"
    )
    err = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stderr
    assert err.startswith("raytrace: compiling the render kernels for this machine (once) ... "
                          "done in "), err


_FAULTS_OF_A_SECOND_ARRAY = (
    "import resource, sys\n"
    "import numpy as np\n"
    "if sys.argv[1] == 'command':\n"
    "    from raytrace.cli.main import main\n"
    "    try:\n        main(['compare', '--help'])\n    except SystemExit:\n        pass\n"
    "def faults():\n    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt\n"
    "np.ones(1 << 18)                         # 2 MiB, freed at once\n"
    "f = faults(); a = np.ones(1 << 18); del a; b = np.ones(1 << 18)\n"
    "print(faults() - f)\n"
)


@pytest.mark.skipif(sys.platform != "linux" or not hasattr(os, "confstr")
                    or "glibc" not in (os.confstr("CS_GNU_LIBC_VERSION") or ""),
                    reason="glibc's malloc")
def test_a_command_reuses_freed_memory_instead_of_faulting_it_in_again():
    """cli/main.py's mallopt: a 2 MiB array (512 pages; under NumPy's 4 MiB for huge pages)
    allocated where one was just freed, twice, costs almost no page faults in a command;
    without it (a plain process: the control showing that the count tells them apart) glibc
    grows its heap again for the first, and the kernel zero-fills it, a fault per page."""
    def faults(kind):
        return int(subprocess.run([sys.executable, "-c", _FAULTS_OF_A_SECOND_ARRAY, kind],
                                  capture_output=True, text=True, check=True).stdout.split()[-1])

    assert faults("command") < 50
    assert faults("plain") > 256


def test_the_command_line_freezes_the_collector_and_a_call_from_python_does_not(pngs):
    """cli/main.py: run as the process's command (argv None), the collector is frozen over what
    the imports made and on again for the command (a batch's cycles are still collected); a
    call from Python (argv given) leaves the caller's collector alone."""
    code = (
        "import atexit, gc, sys\n"
        "from raytrace.cli.main import main\n"
        "a, b = sys.argv[1:]\n"
        "assert main(['compare', a, b]) == 1\n"
        "print('python:', gc.get_freeze_count(), gc.isenabled())\n"
        # the command line's compare ends the process (main._exit_now) once the handlers ran
        "atexit.register(lambda: print('command:', gc.get_freeze_count() > 1000, gc.isenabled()))\n"
        "sys.argv = ['raytrace', 'compare', a, b]\n"
        "main()\n"
    )
    p = subprocess.run([sys.executable, "-c", code, *map(str, pngs)], capture_output=True,
                       text=True)
    lines = p.stdout.splitlines()
    assert p.returncode == 1 and "python: 0 True" in lines and lines[-1] == "command: True True", p


def test_a_command_ends_its_process_without_the_interpreters_teardown(tmp_path):
    """cli/main.py's _exit_now: after a render (here one of bad input, exit 2) run as the
    process's command, the exit handlers run and the streams are flushed, but the modules are
    not torn down (an object's finaliser never runs); called from Python, main returns."""
    code = (
        "import atexit, sys\n"
        "from raytrace.cli.main import main\n"
        "class Torn:\n"
        "    def __del__(self):\n"
        "        print('torn down')\n"
        "torn = Torn()\n"
        "atexit.register(lambda: print('handler ran'))\n"
        "print('buffered', end=' ')\n"
        f"assert main(['render', {str(tmp_path / 'none.yaml')!r}, '-o', 'x.png']) == 2\n"
        f"sys.argv = ['raytrace', 'render', {str(tmp_path / 'none.yaml')!r}, '-o', 'x.png']\n"
        "main()\n"
        "print('after main')\n"
    )
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert p.returncode == 2, p
    assert p.stdout.split() == ["buffered", "handler", "ran"], p
    assert p.stderr.count("none.yaml") == 2, p
