"""The ``raytrace`` command: the parser, its sub-commands (one module each in this package),
logging. Bad input: one line on stderr naming the file and key, exit 2."""

from __future__ import annotations

import argparse
import contextlib
import gc
import importlib
import os
import sys

from ..errors import InputError

# Each of these modules defines ``add_command(subparsers)`` that adds its sub-command and sets
# ``func`` (a function of the parsed args returning the exit status). Add new commands here.
COMMAND_MODULES: list[str] = ["raytrace.cli.render", "raytrace.cli.info", "raytrace.cli.turntable",
                              "raytrace.cli.compare", "raytrace.cli.batch"]


# (name, help) of those commands, so that ``raytrace --help`` lists them and a command imports
# only its own module (``compare`` never loads trimesh, Numba, Embree or Dask). A module not
# listed here is imported for every command; tests/test_startup.py checks that these match.
COMMAND_HELP: dict[str, tuple[str, str]] = {
    "raytrace.cli.render": ("render", "render a YAML scene to an EXR or PNG"),
    "raytrace.cli.info": ("info",
                          "describe a scene (objects, triangles, bounds, lights, materials, "
                              "render plan) without rendering"),
    "raytrace.cli.turntable": ("turntable",
                               "render a ring of views around the scene (frames, a contact "
                                        "sheet and a GIF)"),
    "raytrace.cli.compare": ("compare", "compare an image with a reference "
                                        "(exit 0 pass, 1 fail, 2 bad input)"),
    "raytrace.cli.batch": ("batch", "render a list of scenes and turntables, "
                                    "in-process or on a Dask cluster"),
}


def main(argv: list[str] | None = None) -> int:
    from .. import __version__

    # this process's own command line (not a call from Python): the cycle collector is off while
    # the command's modules and NumPy are imported, and what they made is frozen before and after
    # the command, so no collection walks it, the one at the interpreter's exit included (both
    # took ~35 ms of CPU in a compare; docs/performance.md, start-up)
    entry = argv is None
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = _Parser(prog="raytrace",
                     description="Embree-backed ray tracer for classic surface shading.")
    parser.add_argument("--version", action="version", version=f"raytrace {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)

    chosen = next((a for a in argv if not a.startswith("-")), None)  # top-level flags take no value
    known = chosen in {name for name, _ in COMMAND_HELP.values()}
    cached_code = False
    if entry:
        gc.disable()
        if known and "--no-cache" not in argv:
            from . import code_cache  # the dataclasses' methods compiled once (code_cache.py)

            cached_code = code_cache.install(chosen)
    with _one_blas_thread():
        for module in COMMAND_MODULES:
            name, help_text = COMMAND_HELP.get(module, (None, None))
            if name is not None and name != chosen:
                sub.add_parser(name, help=help_text, add_help=False)   # listed, not loaded
            else:
                importlib.import_module(module).add_command(sub)
        if known:
            import numpy  # noqa: F401 - loaded here, under _one_blas_thread, for every command

            _keep_freed_memory()
    if entry:
        _freeze_collector()
        gc.enable()

    args = parser.parse_args(argv)
    _log_when_imported()
    if getattr(args, "no_cache", False):
        from .. import mesh_cache
        mesh_cache.set_enabled(False)
    try:
        status = args.func(args) or 0
    except InputError as exc:
        print(f"raytrace: error: {exc}", file=sys.stderr)
        status = 2
    except KeyboardInterrupt:
        print("raytrace: interrupted", file=sys.stderr)
        status = 130
    finally:
        if entry:
            _freeze_collector()
        if cached_code:
            code_cache.save()
    if entry and getattr(args, "exit_now", False):
        _exit_now(status)
    return status


def _exit_now(status: int) -> None:
    """End this process now that its command is done: the exit handlers run (``atexit``: the
    ones libraries register), the standard streams are flushed, and the interpreter's teardown,
    which frees every module and object one at a time (8-10 ms after a render here), is left to
    the kernel, which frees the process at once (os._exit; docs/performance.md, start-up). Only
    for commands that start no processes and leave no work running when they return (their pool
    threads idle): ``exit_now`` in their defaults."""
    import atexit

    atexit._run_exitfuncs()
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    os._exit(status)


class _Parser(argparse.ArgumentParser):
    """argparse's parser (its sub-commands' too: they are made of the parent's class) with
    help formatted to the terminal's width found without ``shutil``: argparse's HelpFormatter
    asks shutil.get_terminal_size, and that import (bz2, lzma, fnmatch) took 4-6 ms of every
    command (``python -X importtime``), though only ``--help`` and errors print help."""

    def __init__(self, *args, formatter_class=None, **kwargs):
        super().__init__(*args, formatter_class=formatter_class or _help_formatter, **kwargs)


def _help_formatter(prog: str) -> argparse.HelpFormatter:
    return argparse.HelpFormatter(prog, width=_terminal_columns() - 2)   # argparse's margin


def _terminal_columns() -> int:
    """shutil.get_terminal_size().columns: $COLUMNS, else the terminal's width, else 80."""
    try:
        columns = int(os.environ.get("COLUMNS", ""))
    except ValueError:
        columns = 0
    if columns <= 0:
        try:
            columns = os.get_terminal_size(sys.__stdout__.fileno()).columns
        except (AttributeError, ValueError, OSError):
            columns = 0
    return columns or 80


def _freeze_collector() -> None:
    """gc.freeze(), unless OpenImageIO is loaded: nanobind reports its instances that the
    collector never freed as leaks at the interpreter's exit (one line each, on stderr)."""
    if "OpenImageIO" not in sys.modules:
        gc.freeze()


@contextlib.contextmanager
def _one_blas_thread():
    """NumPy imported with OpenBLAS on one thread (unless the user chose a number): every
    product raytrace computes is small enough to run on its caller's thread, and OpenBLAS's
    idle threads spin for 0.1-0.2 s of CPU after NumPy's import, taken from the render's or
    FLIP's threads on a 2-core machine (docs/performance.md, start-up). The variable is not left
    for child processes (Dask workers, the kernel build)."""
    set_here = "numpy" not in sys.modules and "OPENBLAS_NUM_THREADS" not in os.environ
    if set_here:
        os.environ["OPENBLAS_NUM_THREADS"] = "1"
    try:
        yield
    finally:
        if set_here:
            del os.environ["OPENBLAS_NUM_THREADS"]


# mallopt's parameter numbers (glibc's malloc.h)
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3


def _keep_freed_memory() -> None:
    """Have glibc's malloc keep the memory a command frees for its next allocations: by default
    it gives back the heap's free top beyond twice the last freed mapping's size, and maps
    arrays from 128 KiB on their own, so every new array of a short process (each band of the
    PNG writer, each block of the set-up's temporaries) is zero-filled by the kernel a page
    fault per 4 KiB (5-10 us each here) though one of its size was just freed
    (config.MALLOC_*; docs/performance.md, start-up). Not glibc (no ``mallopt``): its
    defaults. Never for the library: a long-running program keeps its own malloc settings."""
    import ctypes

    from .. import config

    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):
        return
    mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    mallopt(_M_TRIM_THRESHOLD, config.MALLOC_TRIM_THRESHOLD)
    mallopt(_M_MMAP_THRESHOLD, config.MALLOC_MMAP_THRESHOLD)


def _log_when_imported() -> None:
    """The command's log handler (``raytrace: warning: ...`` on stderr): added now if a module
    imported ``logging``, else by the first import of it, on whichever thread, before the
    importer gets the module. ``--help`` and ``compare`` never import logging (its import, with
    traceback's, was 15-25 ms of theirs: docs/performance.md, start-up)."""
    if "logging" in sys.modules:
        _setup_logging()
    elif not any(isinstance(finder, _LoggingImport) for finder in sys.meta_path):
        sys.meta_path.insert(0, _LoggingImport())


class _LoggingImport:
    """On ``sys.meta_path`` until ``logging`` is imported: its module is found by the other
    finders and made by their loader, then ``_setup_logging`` runs (``_SetUpAfter``)."""

    def find_spec(self, name, path=None, target=None):
        if name != "logging":
            return None
        sys.meta_path.remove(self)
        for finder in sys.meta_path:
            find = getattr(finder, "find_spec", None)
            spec = find(name, path, target) if find is not None else None
            if spec is not None:
                spec.loader = _SetUpAfter(spec.loader)
                return spec
        return None


class _SetUpAfter:
    """A module's loader that runs ``_setup_logging`` once the module is executed; anything
    else is the wrapped loader's."""

    def __init__(self, loader):
        self._loader = loader

    def create_module(self, spec):
        return self._loader.create_module(spec)

    def exec_module(self, module):
        self._loader.exec_module(module)
        _setup_logging()

    def __getattr__(self, name):
        return getattr(self._loader, name)


def _setup_logging():
    import logging

    class OneLine(logging.Formatter):
        def format(self, record):
            return f"raytrace: {record.levelname.lower()}: {record.getMessage()}"

    log = logging.getLogger("raytrace")
    if not log.handlers:
        handler = logging.StreamHandler(sys.stderr)
        handler.setFormatter(OneLine())
        log.addHandler(handler)
        log.setLevel(logging.INFO)
        log.propagate = False
    # trimesh logs tracebacks for optional features (e.g. texture loading); keep stderr readable
    logging.getLogger("trimesh").setLevel(logging.ERROR)
