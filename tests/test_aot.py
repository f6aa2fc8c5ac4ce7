"""The ahead-of-time tile kernel (raytrace/pipeline/aot.py): the same images as Numba's JIT
kernel, bit for bit; used only for the argument types it was built for; a stale, corrupt or
foreign entry rebuilt, never loaded; no C compiler: the JIT, said once; the first render on a
machine builds it and says so, later ones import neither Numba nor llvmlite; and the GIL is
released."""

from __future__ import annotations

import inspect
import json
import os
import re
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import numba
import numpy as np
import pytest
from test_preload import real_arguments, textured
from test_tile import scene as tile_scene

from raytrace import embree4
from raytrace.camera import CameraFrame
from raytrace.framing import load_scene
from raytrace.pipeline import aot, tile_kernel
from raytrace.pipeline.fused import FusedCall, fused_placeholder_args
from raytrace.pipeline.options import RenderOptions, RenderStats
from raytrace.pipeline.prepare import prepare
from raytrace.pipeline.render import render
from raytrace.testing.suite import CHECKOUT as ROOT
from raytrace.testing.suite import scene_files

pytestmark = pytest.mark.skipif(isinstance(embree4.load(), str), reason="no Embree 4 C API here")


@pytest.fixture(scope="module")
def module():
    """This machine's ahead-of-time module (built here the first time on a machine)."""
    found = aot.kernel()
    if found is None:
        try:   # a machine that can build must have built it: a failed build is a failure here
            aot._check_compiler()
        except (SystemExit, ImportError) as exc:   # no C compiler, or no numba.pycc
            pytest.skip(f"no ahead-of-time kernel here: {exc}")
        why = aot.machine_dir() / "failed.json"
        pytest.fail("a C compiler works here, yet there is no ahead-of-time kernel: "
                    + (why.read_text() if why.is_file() else "the build wrote no entry"))
    return found


def jit_and_aot(scene, monkeypatch, **kwargs):
    prepared = prepare(scene)
    stats = {}
    for name, flag in (("jit", "0"), ("aot", "1")):
        monkeypatch.setenv("RAYTRACE_AOT", flag)
        stats[name] = RenderStats()
        image = render(scene, prepared=prepared, stats=stats[name], **kwargs)
        stats[name].image = image
    assert stats["jit"].path.endswith("(Numba JIT kernel)"), stats["jit"].path
    assert stats["aot"].path.endswith("(ahead-of-time kernel)"), stats["aot"].path
    return stats["jit"], stats["aot"]


SCENES = {path.stem: path for path in scene_files()}


@pytest.mark.parametrize("threads", [1, 2])
def test_the_ahead_of_time_kernel_renders_the_jit_kernels_image_bit_for_bit(
    module, monkeypatch, threads, tmp_path
):
    scenes = [load_scene(SCENES["showcase"]).with_size(160, 120), tile_scene(), textured(tmp_path)]
    for s in scenes:
        jit, ahead = jit_and_aot(s, monkeypatch, threads=threads)
        assert np.isfinite(ahead.image).all() and ahead.image.std() > 0
        assert np.array_equal(jit.image.view(np.uint32), ahead.image.view(np.uint32))
        assert jit.rays == ahead.rays and jit.work == ahead.work


def test_it_serves_only_the_argument_types_it_was_built_for(module, monkeypatch):
    function, built_for = module
    args = real_arguments(load_scene(SCENES["showcase"]))
    assert aot.spec(args) == built_for == aot.spec(fused_placeholder_args())
    assert aot.render_tile(args) is function
    # each perturbation is a different Numba type too: the JIT kernel (which would specialise)
    names = list(inspect.signature(tile_kernel.render_tile.py_func).parameters)
    read_only = np.arange(4, dtype=np.int64)
    read_only.flags.writeable = False
    perturbed = {
        "float64 image": ("out", np.zeros((4, 3), np.float64)),
        "read-only pixels": ("pixels", read_only),
        "strided pixels": ("pixels", np.arange(8, dtype=np.int64)[::2]),
        "2-d pixels": ("pixels", np.arange(4, dtype=np.int64).reshape(2, 2)),
        "seed as a float": ("seed", 1.0),
        "float32 ambient": ("ambient", np.zeros(3, np.float32)),
    }
    for name, (arg, value) in perturbed.items():
        i = names.index(arg)
        changed = args[:i] + (value,) + args[i + 1 :]
        assert numba.typeof(changed[i]) != numba.typeof(args[i]), name
        assert aot.spec(changed) != built_for, name
        assert aot.render_tile(changed) is tile_kernel.render_tile, name
    monkeypatch.setenv("RAYTRACE_AOT", "0")
    assert aot.render_tile(args) is tile_kernel.render_tile


@pytest.fixture
def entry(module, tmp_path, monkeypatch):
    """A copy of this machine's entry in a folder of its own (RAYTRACE_KERNEL_DIR), nothing
    loaded."""
    source = aot.machine_dir()
    manifest = next(
        p for p in sorted(source.glob("raytrace_tile_*.json")) if aot._valid(p, {}) is not None
    )
    folder = tmp_path / "kernels" / aot.machine_key()
    folder.mkdir(parents=True)
    for path in source.glob(manifest.stem + ".*"):
        shutil.copy2(path, folder / path.name)
    monkeypatch.setenv("RAYTRACE_KERNEL_DIR", str(tmp_path / "kernels"))
    monkeypatch.setattr(aot, "_loaded", {})
    builds = []

    def fake_build(where=None):  # a rebuild: the good entry back, counted
        builds.append(where)
        for path in source.glob(manifest.stem + ".*"):
            shutil.copy2(path, folder / path.name)
        return True

    monkeypatch.setattr(aot, "build", fake_build)
    return folder, folder / manifest.name, builds


def so_of(manifest: Path) -> Path:
    return manifest.parent / json.loads(manifest.read_text())["file"]


def test_an_intact_entry_loads_without_a_build(entry):
    folder, manifest, builds = entry
    found = aot.kernel()
    assert found is not None and builds == []
    assert found[1] == aot.spec(fused_placeholder_args())


@pytest.mark.parametrize(
    "damage",
    [
        "truncated module",
        "one byte changed",
        "module missing",
        "manifest not JSON",
        "kernel source edited",
        "a source of another checkout",
        "another machine",
        "another format",
    ],
)
def test_a_damaged_or_stale_entry_is_rebuilt_never_loaded(entry, damage, monkeypatch):
    folder, manifest, builds = entry
    so = so_of(manifest)
    data = so.read_bytes()
    meta = json.loads(manifest.read_text())
    if damage == "truncated module":
        so.write_bytes(data[: len(data) // 2])
    elif damage == "one byte changed":
        so.write_bytes(data[:1000] + bytes([data[1000] ^ 1]) + data[1001:])
    elif damage == "module missing":
        so.unlink()
    elif damage == "manifest not JSON":
        manifest.write_text(manifest.read_text()[:-20])
    elif damage == "kernel source edited":  # as if tile_kernel.py had changed since the build
        tile_py = next(p for p in meta["sources"] if p.endswith("tile_kernel.py"))
        meta["sources"][tile_py] = "0" * 64
        manifest.write_text(json.dumps(meta))
    elif damage == "a source of another checkout":  # identical bytes, but not this package's file
        other = folder.parent / "other-checkout" / "pipeline" / "tile_kernel.py"
        other.parent.mkdir(parents=True)
        shutil.copy2(aot.PACKAGE / "pipeline" / "tile_kernel.py", other)
        meta["sources"][str(other)] = meta["sources"].pop("pipeline/tile_kernel.py")
        manifest.write_text(json.dumps(meta))
    elif damage == "another machine":
        meta["machine"] = "0" * 16
        manifest.write_text(json.dumps(meta))
    else:
        meta["format"] = aot.FORMAT + 1
        manifest.write_text(json.dumps(meta))
    # what is checked before the module is ever opened: none of these is loaded
    assert aot._load(folder) is None
    found = aot.kernel()
    assert builds == [folder]
    assert found is not None and found[1] == aot.spec(fused_placeholder_args())


def test_processes_starting_at_once_build_once(entry, tmp_path, capfd):
    """While another process holds the build lock (building), a render waits, then loads what
    it built instead of building again."""
    import fcntl

    folder, manifest, builds = entry
    aside = tmp_path / "aside"
    aside.mkdir()
    files = list(folder.glob(manifest.stem + ".*"))
    for path in files:
        path.rename(aside / path.name)
    fd = os.open(folder / "build.lock", os.O_RDWR | os.O_CREAT)
    fcntl.flock(fd, fcntl.LOCK_EX)
    result = []
    waiting = threading.Thread(target=lambda: result.append(aot.kernel()))
    waiting.start()
    deadline = time.monotonic() + 60
    while (
        "waiting for another process" not in capfd.readouterr().err and time.monotonic() < deadline
    ):
        time.sleep(0.05)
    assert waiting.is_alive() and result == []
    for path in files:  # the other process's entry, complete
        (aside / path.name).rename(path)
    os.close(fd)
    waiting.join(60)
    assert result and result[0] is not None and builds == []


def test_a_cache_folder_that_cannot_be_written_means_no_build(entry, tmp_path, monkeypatch):
    (tmp_path / "a-file").write_text("")
    monkeypatch.setenv("RAYTRACE_KERNEL_DIR", str(tmp_path / "a-file" / "kernels"))
    folder, manifest, builds = entry
    assert aot.kernel() is None and builds == []


def test_the_sources_listed_are_the_kernels_own(entry):
    folder, manifest, builds = entry
    names = set(json.loads(manifest.read_text())["sources"])
    assert {
        "pipeline/tile_kernel.py",
        "pipeline/tile_counters.py",
        "kernels.py",
        "texture_kernels.py",
        "embree4.py",
        "embree4_scene.py",
        "config.py",
        "pipeline/aot.py",
    } <= names
    # read from the sources: the same whatever this process has imported
    assert {aot._source_name(p) for p in aot._kernel_sources()} == names
    # edits elsewhere keep it: commands, turntables, batches, image files, the per-stage pipeline
    assert not [n for n in names if n.startswith(("cli/", "turntables/", "distributed/", "io/"))]
    assert not names & {"pipeline/render.py", "pipeline/shade.py", "geometry.py"}


def test_an_interpreter_that_cannot_be_started_again_builds_in_process(
    tmp_path, monkeypatch, capfd
):
    """Where sys.executable cannot be run as a program (a sandbox), the build runs in the
    render's process; its failure is said and remembered the same way."""

    def no_exec(*args, **kwargs):
        raise PermissionError(13, "Permission denied", sys.executable)

    monkeypatch.setattr(subprocess, "run", no_exec)
    calls = []
    monkeypatch.setattr(aot, "_build_here", calls.append)
    assert aot.build(tmp_path) and calls == [tmp_path]
    assert re.fullmatch(r".*\.\.\. done in \d+\.\d s\n", capfd.readouterr().err)

    def fails(folder):
        raise SystemExit("no working C compiler (cc: not found)")

    monkeypatch.setattr(aot, "_build_here", fails)
    assert not aot.build(tmp_path)
    assert (
        "failed (no working C compiler (cc: not found)); using Numba's JIT kernels"
        in capfd.readouterr().err
    )
    assert aot._failed(tmp_path)


def test_without_a_c_compiler_the_render_uses_the_jit_and_says_so_once(
    tmp_path, monkeypatch, capfd
):
    monkeypatch.setenv("RAYTRACE_KERNEL_DIR", str(tmp_path / "kernels"))
    monkeypatch.setenv("CC", str(tmp_path / "no-such-cc"))
    monkeypatch.setattr(aot, "_loaded", {})
    s = tile_scene()
    monkeypatch.setenv("RAYTRACE_AOT", "0")
    render(s)  # the JIT kernel loaded (or compiled) before listening
    monkeypatch.delenv("RAYTRACE_AOT")
    capfd.readouterr()
    stats = RenderStats()
    image = render(s, stats=stats)
    err = capfd.readouterr().err
    assert re.fullmatch(
        r"raytrace: building the render kernels for this machine \(once\) \.\.\. failed "
        r"\(no working C compiler \(.*no-such-cc.*\)\); using Numba's JIT kernels\n",
        err,
    ), err
    assert stats.path.endswith("(Numba JIT kernel)")
    monkeypatch.setenv("RAYTRACE_AOT", "0")
    assert np.array_equal(image, render(s))
    # remembered for this machine: the next process does not try again
    monkeypatch.delenv("RAYTRACE_AOT")
    monkeypatch.setattr(aot, "_loaded", {})
    monkeypatch.setattr(aot, "build", lambda folder=None: pytest.fail("built again"))
    assert aot.kernel() is None
    render(s)
    assert capfd.readouterr().err == ""


def test_a_render_from_the_built_module_imports_no_numba_and_is_the_jits_image(module, tmp_path):
    """A process rendering with this machine's module (built by the first render on the machine:
    CI's Quick start, or the ``module`` fixture) prints nothing, imports neither Numba nor
    llvmlite, and writes the JIT kernel's image byte for byte. (A build from nothing takes ~30 s:
    the build's notice is test_an_interpreter_that_cannot_be_started_again_builds_in_process,
    and a build that fails where a C compiler works fails ``module``.)"""
    scene = str(ROOT / "scenes" / "showcase.yaml")
    probe = (
        "import sys; from raytrace.cli.main import main; code = main(sys.argv[1:]); "
        "print(sorted(m for m in ('numba', 'llvmlite', 'scipy', 'embreex') if m in sys.modules)); "
        "sys.exit(code)"
    )

    def run(out, **extra):
        p = subprocess.run(
            [sys.executable, "-c", probe, "render", scene, "-o", str(tmp_path / out),
             "--width", "96", "--height", "72"],
            capture_output=True, text=True, env={**os.environ, **extra}, cwd=tmp_path,
            timeout=900,
        )
        assert p.returncode == 0, p.stderr[-2000:]
        return p.stderr, p.stdout.strip().splitlines()[-1]

    run("warm.png")   # the mesh cache: a cold one parses the mesh with trimesh (and scipy)
    err, modules = run("aot.png")
    assert err == "" and modules == "[]"
    _, jit_modules = run("jit.png", RAYTRACE_AOT="0")
    assert "numba" in jit_modules
    assert (tmp_path / "aot.png").read_bytes() == (tmp_path / "jit.png").read_bytes()


def test_the_kernel_releases_the_gil(module):
    """While one thread is inside the ahead-of-time kernel, another runs Python: with the GIL
    held through the call, no tick of the other thread could fall between its start and end."""
    function, _ = module
    s = load_scene(SCENES["showcase"]).with_image(samples=4)
    prepared = prepare(s)
    frame = CameraFrame.from_camera(s.camera, s.image.width, s.image.height)
    call = FusedCall(prepared, frame, s.image.samples, RenderOptions())
    n = s.image.width * s.image.height
    pixels = np.arange(n, dtype=np.int64)
    out = np.empty((n, 3), np.float32)
    args = call.arguments(
        pixels,
        pixels,
        out,
        np.zeros(tile_kernel.N_COUNTERS, np.int64),
        np.zeros(len(tile_kernel.STAGES), np.int64),
    )
    assert aot.render_tile(args) is function
    ticks, span, running = [], [], threading.Event()

    def python_loop():
        running.set()
        while len(span) < 2:
            ticks.append(time.perf_counter())
            time.sleep(0.0005)

    other = threading.Thread(target=python_loop)
    other.start()
    running.wait()
    span.append(time.perf_counter())
    function(*args)
    span.append(time.perf_counter())
    other.join()
    # the middle half of the call: clear of the switch intervals (5 ms) at either end, in
    # which the other thread could run before the call starts or after it returns
    quarter = (span[1] - span[0]) / 4
    assert quarter > 0.01, span[1] - span[0]
    inside = [t for t in ticks if span[0] + quarter < t < span[1] - quarter]
    assert len(inside) >= 10, (len(inside), span[1] - span[0])
