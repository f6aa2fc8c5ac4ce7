"""The methods ``dataclasses`` generates for raytrace's classes, compiled once per machine.

A ``@dataclass`` builds each method it adds (``__init__``, ``__repr__``, ``__eq__``, ``__hash__``,
a frozen class's ``__setattr__`` and ``__delattr__``) as source text and runs it with ``exec``,
which compiles it first: about 0.3 ms a method here, 135 of them, 40 ms of every render's
imports (docs/performance.md, start-up). ``install`` has the ``dataclasses`` module's ``exec``
take, for functions of raytrace's own modules only, the code object compiled from exactly that
text before (a dict keyed by the text), else compile it and keep it; new ones are written at
exit. Running a code object compiled from a text is what ``exec`` of the text does
(``dont_inherit``: dataclasses.py has no ``__future__`` imports to pass on), so the classes are
the same; any other module's dataclasses, or another ``exec``, go to the built-in.

The file: ``code/dataclasses-<Python's bytecode magic>.bin`` in the cache folder (io/cache.py),
a header (magic, CRC-32 of the rest) then ``marshal`` of the dict; a truncated, corrupt or
foreign file is ignored and rewritten, never used; written to a temporary file and renamed
(atomic.py); past MAX_ENTRIES texts only those of the process writing it are kept.
``RAYTRACE_NO_CACHE`` turns it off, as it does the other caches; ``--no-cache`` (parsed after the
imports, which read the file) keeps it from being written.
"""

from __future__ import annotations

import sys
import threading

_MAGIC = b"RTDCODE1"
_table: dict | None = None      # source text -> code object, loaded at the first use
_new = 0                        # entries compiled in this process, not yet written
_lock = threading.Lock()        # classes are made on two threads at once (warmup.preload's)
_used: set = set()              # texts this process ran
# entries kept when a file grows past this (edited checkouts add texts): this process's only;
# a render runs 135 (about 1.2 KB each)
MAX_ENTRIES = 1024


def install() -> None:
    """Serve raytrace's dataclass methods from the cache: now if ``dataclasses`` is imported,
    else as soon as it is (importing it here would cost ``import raytrace`` 15-20 ms)."""
    from . import cache

    if not cache.enabled():
        return
    if "dataclasses" in sys.modules:
        _patch(sys.modules["dataclasses"])
    elif not any(isinstance(f, _AfterDataclasses) for f in sys.meta_path):
        sys.meta_path.insert(0, _AfterDataclasses())


def _patch(module) -> None:
    if getattr(module, "exec", None) is not _exec:
        module.exec = _exec        # a module global: it shadows the built-in for that module


def _exec(source, globals=None, locals=None, /):
    """``exec``, for dataclasses.py: a text making a function of a raytrace module runs from
    its cached code object."""
    name = globals.get("__name__", "") if isinstance(globals, dict) else ""
    if not (isinstance(source, str) and isinstance(name, str) and name.startswith("raytrace.")):
        return exec(source, globals, locals)
    table = _load()
    _used.add(source)
    code = table.get(source)
    if code is None:
        global _new
        code = table[source] = compile(source, "<string>", "exec", dont_inherit=True)
        if _new == 0:
            import atexit

            atexit.register(_save)
        _new += 1
    return exec(code, globals, locals)


def path():
    """The cache file of this Python (code objects are its bytecode's)."""
    import importlib.util

    from . import cache

    return cache.cache_dir() / "code" / f"dataclasses-{importlib.util.MAGIC_NUMBER.hex()}.bin"


def _load() -> dict:
    global _table
    if _table is None:
        with _lock:
            if _table is None:
                _table = _read()
    return _table


def _read() -> dict:
    """The file's table when it is whole and of this Python, else an empty one."""
    import marshal
    import zlib

    try:
        data = path().read_bytes()
        if data[:8] != _MAGIC or int.from_bytes(data[8:12], "little") != zlib.crc32(data[12:]):
            return {}
        table = marshal.loads(data[12:])
    except (OSError, ValueError, EOFError, TypeError):
        return {}
    code = type(_read.__code__)
    if not isinstance(table, dict) or not all(
            isinstance(k, str) and isinstance(v, code) for k, v in table.items()):
        return {}
    return table


def _save() -> None:
    """Write the table (the file's entries and this process's) atomically; any error only
    costs the next process its compiles."""
    global _new
    from . import cache

    if not _new or not cache.enabled():       # --no-cache since: nothing written
        return
    import marshal
    import zlib

    from .atomic import atomic_output

    try:
        table = {**_read(), **_load()}
        if len(table) > MAX_ENTRIES:
            table = {k: v for k, v in table.items() if k in _used}
        body = marshal.dumps(table)
        with atomic_output(path()) as tmp:
            with open(tmp, "wb") as f:
                f.write(_MAGIC + zlib.crc32(body).to_bytes(4, "little") + body)
        _new = 0
    except Exception:  # noqa: BLE001 - a cache must never fail a command
        pass


class _AfterDataclasses:
    """A meta-path finder for the one module ``dataclasses``: the real spec, whose loader
    patches the module once it has run, then takes this finder out of ``sys.meta_path``."""

    _busy = False

    def find_spec(self, name, path=None, target=None):
        if name != "dataclasses" or self._busy:
            return None
        import importlib.util

        self._busy = True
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
                if finder in sys.meta_path:
                    sys.meta_path.remove(finder)
                spec.loader = module.__loader__ = real
                real.exec_module(module)
                _patch(module)

        spec.loader = Loader()
        return spec
