"""The tile kernel ahead of time: a plain extension module, so that a render need not import Numba.

tile_kernel.render_tile is Numba code. Loaded through Numba, it costs a render's process a few
tenths of a second, mostly holding the GIL: importing Numba and llvmlite, Numba's first-dispatch
set-up (which imports scipy.linalg) and unpickling the cached machine code (docs/performance.md has
the measurement). The same function compiled ahead of time by ``numba.pycc`` is a CPython
extension module that imports in about a millisecond and needs neither Numba nor llvmlite (only
NumPy's C API).

Built once per machine: the first render that runs the tile kernel without a usable module
builds one (``build``: a subprocess, ``python -m raytrace.pipeline.aot FOLDER``, tens of
seconds, said on stderr like a first JIT compile) and uses it; later processes load it
(``kernel``). Where: ``RAYTRACE_KERNEL_DIR``, else ``kernels/`` in mesh_cache.cache_dir();
inside, a folder per machine key (``machine_key``: this format, Python, NumPy, Numba, llvmlite,
the CPU's model and flags) holding entries ``<name>.json`` + ``<name>.<ext>``. An entry's
manifest records the module's BLAKE2b hash, the argument types it was compiled for (``spec``) and
every raytrace source file loaded with the kernel, with its hash: an entry is used only when
all of them match (so an edited kernel, a truncated or foreign file, a module of another
version is rebuilt, never loaded; an edit elsewhere in the package keeps it). Entries are
written to temporary names and renamed, the manifest last, so processes building at once leave
complete entries, and a lock (``build.lock``) has processes starting at once build only once;
entries beyond the config.AOT_KEEP newest are removed. A cache folder that cannot be written
means no build (the JIT).

Same code, same bits: the module is compiled from render_tile's Python source with the
dispatcher's own options (nogil, error_model numpy, no bounds checks) for this CPU's name and
features (what the JIT targets), so its images are bit-identical to the JIT kernel's
(tests/test_aot.py); its wrapper releases the GIL as the dispatcher does, so tiles still run on
threads in parallel, and the Embree function pointers arrive as integers as before.

The JIT kernel (Numba's cache) stays the fallback, used whenever the module is unavailable: no
working C compiler (pycc compiles Numba's runtime and links with the system's compiler), no
numba.pycc (pending deprecation in Numba), a build that fails or takes over
config.AOT_BUILD_TIMEOUT_S (said once, then remembered per machine key in ``failed.json``;
delete it to retry), arguments of other types than the module was built for, ``RAYTRACE_AOT=0``.
"""

from __future__ import annotations

import contextlib
import importlib.machinery
import importlib.util
import json
import os
import sys
import threading
import time
from pathlib import Path

from .. import config
from ..io.digest import blake2b, sha256

FORMAT = 2                  # 2: sources named relative to the package, not by absolute path
PREFIX = "raytrace: building the render kernels for this machine (once)"
_NAME = "raytrace_tile"

PACKAGE = Path(__file__).resolve().parent.parent   # the raytrace package's folder
_lock = threading.Lock()
_loaded: dict = {}          # folder -> (function, spec) or None (unavailable); one try per process


def enabled() -> bool:
    return os.environ.get("RAYTRACE_AOT", "").strip() not in ("0", "no", "off", "false")


def kernel_dir() -> Path:
    """RAYTRACE_KERNEL_DIR, else ``kernels`` in the user's cache folder."""
    if os.environ.get("RAYTRACE_KERNEL_DIR"):
        return Path(os.environ["RAYTRACE_KERNEL_DIR"]).expanduser()
    from ..mesh_cache import cache_dir

    return cache_dir() / "kernels"


# --------------------------------------------------------------------------------------------
# The kernel for a call
# --------------------------------------------------------------------------------------------

def render_tile(args: tuple):
    """The tile kernel for a call with ``args`` (fused.FusedCall.arguments): the ahead-of-time
    module's render_tile when it is (or can now be) built for exactly these argument types,
    else tile_kernel.render_tile (Numba's)."""
    found = kernel() if enabled() else None
    if found is not None and spec(args) == found[1]:
        return found[0]
    from . import tile_kernel

    return tile_kernel.render_tile


def describe(function) -> str:
    """What ``function`` (render_tile's answer) is, for ``--stats``."""
    if type(function).__name__ == "builtin_function_or_method":
        return "ahead-of-time kernel"
    return "Numba JIT kernel"


def kernel(build_missing: bool = True):
    """(function, spec) of this machine's ahead-of-time module, loading it once per process and
    building it first when it is missing or stale (``build_missing``); None when unavailable."""
    folder = machine_dir()
    with _lock:
        if folder in _loaded:
            return _loaded[folder]
        found = _load(folder)
        if found is None and build_missing and not _failed(folder):
            with _build_lock(folder) as writable:
                if writable:                 # else no build (a read-only cache): the JIT
                    found = _load(folder)    # another process may have built it meanwhile
                    if found is None and not _failed(folder) and build(folder):
                        found = _load(folder)
        if found is not None or build_missing:
            _loaded[folder] = found
        return found


def spec(args) -> tuple:
    """The argument types as pycc compiled them: per array (dtype, ndim, C-contiguous,
    writeable, aligned), per scalar its Python type's name. Numba's typeof tells the same
    apart (tests/test_aot.py), without importing Numba."""
    out = []
    for a in args:
        if hasattr(a, "dtype") and hasattr(a, "ndim") and hasattr(a, "flags"):
            f = a.flags
            out.append(("array", a.dtype.str, a.ndim, bool(f.c_contiguous), bool(f.writeable),
                        bool(f.aligned)))
        else:
            out.append((type(a).__name__,))
    return tuple(out)


def _load(folder: Path):
    """The first valid entry's (function, spec), or None."""
    try:
        manifests = sorted(folder.glob("*.json"), key=lambda p: p.stat().st_mtime, reverse=True)
    except OSError:
        return None
    digests: dict = {}
    for manifest in manifests:
        if manifest.name == "failed.json":
            continue
        entry = _valid(manifest, digests)
        if entry is None:
            continue
        try:
            loader = importlib.machinery.ExtensionFileLoader(entry["module"],
                                                             str(folder / entry["file"]))
            module_spec = importlib.util.spec_from_loader(entry["module"], loader)
            module = importlib.util.module_from_spec(module_spec)
            loader.exec_module(module)
            return module.render_tile, tuple(tuple(x) for x in entry["spec"])
        except (ImportError, OSError, AttributeError):
            continue
    return None


def _valid(manifest: Path, digests: dict):
    """The manifest's contents when its module and every source file it lists are unchanged."""
    try:
        entry = json.loads(manifest.read_text())
        if entry.get("format") != FORMAT or entry.get("machine") != machine_key():
            return None
        if _digest(manifest.parent / entry["file"]) != entry["blake2b"]:
            return None
        for name, digest in entry["sources"].items():
            if Path(name).is_absolute() or ".." in Path(name).parts:
                return None
            if name not in digests:   # this process's package's file, not the builder's checkout's
                digests[name] = _digest(PACKAGE / name)
            if digests[name] != digest:
                return None
        return entry
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return None


def _digest(path: Path) -> str:
    return blake2b(path.read_bytes(), digest_size=32).hexdigest()


# --------------------------------------------------------------------------------------------
# The machine
# --------------------------------------------------------------------------------------------

_machine = None


def machine_key() -> str:
    """What the module's machine code depends on besides the kernel's source: the format, the
    interpreter's ABI, NumPy's version, Numba's and llvmlite's (their version files' bytes, read
    without importing them) and the CPU (model and flags: the JIT's target)."""
    global _machine
    if _machine is None:
        import numpy

        parts = [str(FORMAT), sys.version, importlib.machinery.EXTENSION_SUFFIXES[0],
                 numpy.__version__, _package_file("numba", "_version.py"),
                 _package_file("llvmlite", "_version.py"), _cpu()]
        _machine = sha256("\0".join(parts).encode()).hexdigest()[:16]
    return _machine


def machine_dir() -> Path:
    return kernel_dir() / machine_key()


def _package_file(package: str, name: str) -> str:
    spec = importlib.util.find_spec(package)
    if spec is None or not spec.submodule_search_locations:
        return f"{package} missing"
    try:
        return (Path(list(spec.submodule_search_locations)[0]) / name).read_text()
    except OSError:
        return f"{package} unreadable"


def _cpu() -> str:
    """The first processor's model name and flags (/proc/cpuinfo), else platform's description."""
    try:
        with open("/proc/cpuinfo") as f:
            lines = {}
            for line in f:
                if not line.strip():
                    break
                key, _, value = line.partition(":")
                lines[key.strip()] = value.strip()
        return f"{lines.get('model name')}\0{lines.get('flags')}"
    except OSError:
        import platform

        return f"{platform.machine()}\0{platform.processor()}"


# --------------------------------------------------------------------------------------------
# Building
# --------------------------------------------------------------------------------------------

def build(folder: Path | None = None) -> bool:
    """Build this machine's module into ``folder`` (machine_dir()) in a subprocess, saying so on
    stderr; True when an entry was written. A failure is remembered (``failed.json``)."""
    import subprocess

    folder = folder or machine_dir()
    start = time.perf_counter()
    tty = _isatty()
    if tty:
        sys.stderr.write(PREFIX + " ...")
        sys.stderr.flush()
    env = dict(os.environ)
    package_root = str(Path(__file__).resolve().parent.parent)
    env["PYTHONPATH"] = os.pathsep.join([package_root, *filter(None, [env.get("PYTHONPATH")])])
    env["RAYTRACE_AOT"] = "0"           # the build itself never looks for a module
    try:
        done = subprocess.run([sys.executable, "-m", "raytrace.pipeline.aot", str(folder)], env=env,
                              capture_output=True, text=True, timeout=config.AOT_BUILD_TIMEOUT_S)
        ok, why = done.returncode == 0, _last_line(done.stderr) or f"exit status {done.returncode}"
    except subprocess.TimeoutExpired:
        ok, why = False, f"took over {config.AOT_BUILD_TIMEOUT_S:g} s"
    except OSError:
        # this interpreter cannot be started again as a program (a sandbox): build in here
        ok, why = _build_in_process(folder)
    seconds = time.perf_counter() - start
    tail = f"done in {seconds:.1f} s" if ok else f"failed ({why}); using Numba's JIT kernels"
    sys.stderr.write(f" {tail}\n" if tty else f"{PREFIX} ... {tail}\n")
    sys.stderr.flush()
    if not ok:
        with contextlib.suppress(OSError):
            from ..io.atomic import write_text

            failure = {"machine": machine_key(), "reason": why}
            write_text(folder / "failed.json", json.dumps(failure) + "\n")
    return ok


@contextlib.contextmanager
def _build_lock(folder: Path):
    """Hold ``folder``/build.lock (flock) around a build, so that processes starting at once
    build once: the others wait, saying so, then load what was built. Yields False when the
    folder cannot be created or written."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd = os.open(folder / "build.lock", os.O_RDWR | os.O_CREAT, 0o666)
    except OSError:
        yield False
        return
    try:
        try:
            import fcntl
        except ImportError:  # not POSIX: builds may then run side by side (entries stay whole)
            fcntl = None
        if fcntl is not None:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                sys.stderr.write("raytrace: waiting for another process building the render "
                                 "kernels\n")
                sys.stderr.flush()
                fcntl.flock(fd, fcntl.LOCK_EX)
        yield True
    finally:
        os.close(fd)                         # releases the lock


def _build_in_process(folder: Path) -> tuple[bool, str]:
    """_build_here in this process (it then holds Numba, which the render would load anyway)."""
    try:
        _build_here(folder)
        return True, ""
    except SystemExit as exc:                # a one-line reason
        return False, str(exc)
    except Exception as exc:                 # noqa: BLE001 - any failure: the JIT kernel
        return False, _last_line(f"{type(exc).__name__}: {exc}")


def _failed(folder: Path) -> bool:
    try:
        return json.loads((folder / "failed.json").read_text()).get("machine") == machine_key()
    except (OSError, ValueError, AttributeError):
        return False


def _last_line(text: str) -> str:
    lines = [x.strip() for x in (text or "").splitlines() if x.strip()]
    return lines[-1][:300] if lines else ""


def _isatty() -> bool:
    try:
        return sys.stderr.isatty()
    except (AttributeError, ValueError):
        return False


def _build_here(folder: Path) -> None:
    """The build (in the subprocess): compile tile_kernel.render_tile with pycc for this machine,
    check the module on a call on no pixels, write the entry. Raises (a one-line reason) on
    failure."""
    import secrets
    import shutil

    import numpy as np

    _check_compiler()
    from . import tile_kernel

    sources = {_source_name(p): _digest(p) for p in sorted(_kernel_sources(tile_kernel.__name__))}
    from .fused import fused_placeholder_args

    args = fused_placeholder_args()
    named = json.dumps([machine_key(), sorted(sources.items())]).encode()
    digest = sha256(named).hexdigest()[:16]
    module_name = f"{_NAME}_{digest}"
    folder.mkdir(parents=True, exist_ok=True)
    work = folder / f".build-{os.getpid()}-{secrets.token_hex(4)}"
    work.mkdir()
    try:
        filename = _compile(tile_kernel.render_tile, args, module_name, work)
        # the new module must load and run (no pixels) before it is published
        loader = importlib.machinery.ExtensionFileLoader(module_name, str(work / filename))
        module = importlib.util.module_from_spec(importlib.util.spec_from_loader(module_name,
                                                                                 loader))
        loader.exec_module(module)
        module.render_tile(*args)
        final = folder / filename
        os.replace(work / filename, final)
        entry = {"format": FORMAT, "machine": machine_key(), "module": module_name,
                 "file": filename, "blake2b": _digest(final),
                 "spec": [list(x) for x in spec(args)], "sources": sources,
                 "numpy": np.__version__, "built": time.strftime("%Y-%m-%d %H:%M:%S")}
        from ..io.atomic import write_text

        write_text(folder / f"{module_name}.json", json.dumps(entry, indent=1) + "\n")
    finally:
        shutil.rmtree(work, ignore_errors=True)
    _evict(folder, keep=config.AOT_KEEP)


def _source_name(path: Path) -> str:
    """A source file's name in a manifest: its path inside the package
    (``pipeline/tile_kernel.py``), so an entry built from another checkout or install is checked
    against this one's files."""
    return path.resolve().relative_to(PACKAGE).as_posix()


def _kernel_sources(name: str = "raytrace.pipeline.tile_kernel") -> set[Path]:
    """The files the kernel's code can come from: module ``name``'s and those of every module of
    the package it imports (at any depth, lazy imports too), transitively; and this builder's.
    Read from the sources, so the answer does not depend on what this process has loaded. An
    edit elsewhere in the package keeps the entry."""
    import ast

    files, seen, todo = {Path(__file__)}, set(), [name]
    while todo:
        module = todo.pop()
        if module in seen:
            continue
        seen.add(module)
        try:
            spec = importlib.util.find_spec(module)
        except (ImportError, ValueError):   # ``from m import a_name``: not a module
            continue
        if spec is None or not (spec.origin or "").endswith(".py"):
            continue
        path = Path(spec.origin)
        files.add(path)
        package = module if path.name == "__init__.py" else module.rpartition(".")[0]
        for node in ast.walk(ast.parse(path.read_bytes())):
            if isinstance(node, ast.ImportFrom):
                parts = package.split(".")
                base = parts[:len(parts) - node.level + 1] if node.level else []
                target = ".".join(base + ([node.module] if node.module else []))
                todo += [target] + [f"{target}.{a.name}" for a in node.names]
            elif isinstance(node, ast.Import):
                todo += [a.name for a in node.names]
        todo = [m for m in todo if m.split(".")[0] == "raytrace"]
    return files


def _check_compiler() -> None:
    """pycc compiles C (Numba's runtime and module glue): fail at once, before the minutes of
    LLVM, when the system's C compiler cannot build a trivial file."""
    import tempfile

    from numba.pycc import platform  # distutils' compiler as pycc configures it

    compiler = platform.new_compiler()
    platform.customize_compiler(compiler)
    with tempfile.TemporaryDirectory() as tmp:
        source = Path(tmp) / "probe.c"
        source.write_text("int main(void) { return 0; }\n")
        try:
            compiler.compile([str(source)], output_dir=tmp)
        except Exception as exc:    # CompileError, a missing executable (OSError), ...
            raise SystemExit(f"no working C compiler ({' '.join(compiler.compiler_so[:1])}: "
                             f"{_last_line(str(exc)) or type(exc).__name__})") from None


def _compile(dispatcher, args, module_name: str, work: Path) -> str:
    """Compile ``dispatcher``'s Python function for ``args``' types into the extension
    ``module_name`` in ``work``, with the dispatcher's options for the host CPU; its file name."""
    import numba
    from numba.core import codegen, cpu, types
    from numba.pycc import CC, compiler, platform

    # the dispatcher's options, as its own compile parses them (nogil -> the GIL released, ...)
    options = dict(dispatcher.targetoptions)
    options.pop("cache", None)
    base = compiler.Flags

    class Flags(base):
        def __init__(self, *a, **k):
            super().__init__(*a, **k)
            cpu.CPUTargetOptions.parse_as_flags(self, options)

    # the JIT's target: this CPU's name and its features (pycc's default is a generic CPU)
    features = codegen.AOTCPUCodegen._customize_tm_features
    codegen.AOTCPUCodegen._customize_tm_features = lambda self: self._get_host_cpu_features()
    # our own C check ran; pycc's also demands a C++ compiler, which it does not use
    works = platform.external_compiler_works
    platform.external_compiler_works = lambda: True
    compiler.Flags = Flags
    try:
        cc = CC(module_name)
        cc.output_dir = str(work)
        cc.target_cpu = "host"
        cc.export("render_tile", types.void(*(numba.typeof(a) for a in args)))(dispatcher.py_func)
        cc.compile()
        return cc.output_file
    finally:
        compiler.Flags = base
        codegen.AOTCPUCodegen._customize_tm_features = features
        platform.external_compiler_works = works


def _evict(folder: Path, keep: int) -> None:
    """Remove all but the ``keep`` newest entries, and the work folders of builds killed over
    config.AOT_BUILD_TIMEOUT_S ago."""
    import shutil

    for work in folder.glob(".build-*"):
        with contextlib.suppress(OSError):
            if time.time() - work.stat().st_mtime > config.AOT_BUILD_TIMEOUT_S:
                shutil.rmtree(work, ignore_errors=True)
    entries = sorted(folder.glob(f"{_NAME}_*.json"), key=lambda p: p.stat().st_mtime,
                     reverse=True)
    for manifest in entries[keep:]:
        for path in folder.glob(manifest.stem + ".*"):
            with contextlib.suppress(OSError):
                path.unlink()


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 1:
        print("usage: python -m raytrace.pipeline.aot FOLDER", file=sys.stderr)
        return 2
    _build_here(Path(argv[0]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
