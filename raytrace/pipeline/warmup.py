"""The first render after an install compiles the kernels for this machine: say so on stderr.

Numba compiles the per-hit kernels the first time they run and caches the machine code (in the
package's ``__pycache__``, or a user folder when that is read-only); later processes load it in a
fraction of a second. A render during which Numba really compiles something (its
``numba:compile`` event, which a cache load does not fire) prints one line on stderr:

    raytrace: compiling the render kernels for this machine (once) ... done in 3.6 s

(on a terminal the first half as it starts; elsewhere the whole line when it is done). Whatever
kernels the pipeline has, they are covered: the hook is the event, not a list of functions.
"""

from __future__ import annotations

import functools
import sys
import threading
import time

_lock = threading.Lock()
_listening = False
_renders = 0             # renders running now (threads)
_started = None          # perf_counter of the first compile not yet reported, or None
_depth = 0               # nesting of compile events (a kernel compiles the functions it calls)
_tty = False

PREFIX = "raytrace: compiling the render kernels for this machine (once)"


def announce_compilation(func):
    """Decorator for ``render``: report the kernels it compiles, once per stretch of compiling."""

    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        global _renders
        _listen()
        with _lock:
            _renders += 1
        try:
            return func(*args, **kwargs)
        finally:
            with _lock:
                _renders -= 1
                if _renders == 0:
                    _report()

    return wrapper


def _listen() -> None:
    """Have Numba's compile events counted: now if Numba is imported, else as soon as it is,
    wherever in the render that happens (a render served by the ahead-of-time tile kernel,
    aot.py, never imports it, and must not for this)."""
    global _listening
    if _listening:
        return
    with _lock:
        if _listening:
            return
        _listening = True
        if "numba" in sys.modules:
            _register()
        else:
            sys.meta_path.insert(0, _AfterNumba())


class _AfterNumba:
    """A meta-path finder for the one module ``numba``: the real spec, whose loader registers
    the listener once the package has run and then takes this finder out of ``sys.meta_path``
    (the module keeps the real loader). It stays until Numba is really imported: a mere
    ``importlib.util.find_spec("numba")`` (aot.machine_key reads Numba's version that way)
    must not disarm it."""

    _busy = False

    def find_spec(self, name, path=None, target=None):
        if name != "numba" or self._busy:
            return None
        import importlib.util

        self._busy = True              # the real finders' spec, not this finder's again
        try:
            spec = importlib.util.find_spec(name)
        finally:
            self._busy = False
        if spec is None or spec.loader is None or not hasattr(spec.loader, "exec_module"):
            return spec
        real, finder = spec.loader, self

        class Loader:
            def create_module(self, spec):
                return real.create_module(spec)

            def exec_module(self, module):
                import contextlib

                with contextlib.suppress(ValueError):
                    sys.meta_path.remove(finder)
                spec.loader = module.__loader__ = real
                real.exec_module(module)
                _register()

        spec.loader = Loader()
        return spec


def _register() -> None:
    from numba.core import event

    class Listener(event.Listener):
        def on_start(self, ev):
            global _depth, _started, _tty
            with _lock:
                _depth += 1
                if _depth == 1 and _started is None and _renders > 0:
                    _started = time.perf_counter()
                    _tty = _isatty()
                    if _tty:
                        sys.stderr.write(PREFIX + " ...")
                        sys.stderr.flush()

        def on_end(self, ev):
            global _depth
            with _lock:
                _depth -= 1

    event.register("numba:compile", Listener())


def _report() -> None:
    """Finish the line of a compile that happened (called with the lock held)."""
    global _started
    if _started is None:
        return
    seconds = time.perf_counter() - _started
    _started = None
    if _tty:
        sys.stderr.write(f" done in {seconds:.1f} s\n")
    else:
        sys.stderr.write(f"{PREFIX} ... done in {seconds:.1f} s\n")
    sys.stderr.flush()


def _isatty() -> bool:
    try:
        return sys.stderr.isatty()
    except (AttributeError, ValueError):
        return False


def preload(scene) -> threading.Thread | None:
    """Start loading what a render of ``scene`` about to be set up will need, on a background
    thread: the Embree library and the tile kernel (fused.preload_fused_kernel: the
    ahead-of-time module, or Numba's cache load and first-dispatch set-up). They then run beside
    the scene's set-up instead of after it; what holds the GIL gains only against the set-up's
    GIL-free parts (file reads, Embree's build, NumPy). Nothing of OpenImageIO runs here: a
    process leaving (bad input) while a thread is inside its C++ aborts. Only for a scene
    that will run the tile kernel (``runs_tile_kernel``), so that no other render loads or
    compiles a kernel it does not use; returns the thread, or None."""
    if not runs_tile_kernel(scene):
        return None

    def run():
        try:
            from .. import embree4_scene as embree4
            from .fused import preload_fused_kernel
            if embree4.library_path() is not None and not isinstance(embree4.load(), str):
                preload_fused_kernel()
        except Exception:   # the render itself then loads (or fails) as it would have
            pass

    thread = threading.Thread(target=run, name="raytrace-preload", daemon=True)
    thread.start()
    return thread


def runs_tile_kernel(scene) -> bool:
    """Whether a render of ``scene`` with the command line's options will run
    tile_kernel.render_tile, judged from the scene alone (render.fused_reason says it after set-up;
    a scene defining Gooch materials it does not use is judged not to, and merely loses the head
    start)."""
    import os

    return not (scene.image.adaptive or scene.image.aovs or scene.image.alpha
                or any(m.model == "gooch" for m in scene.materials.values())
                or os.environ.get("RAYTRACE_RAYS", "").strip().lower() == "embreex")
