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
    global _listening
    if _listening:
        return
    with _lock:
        if _listening:
            return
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
        _listening = True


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
