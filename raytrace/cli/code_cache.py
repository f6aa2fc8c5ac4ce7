"""The dataclasses' generated methods, compiled once and kept in the cache folder.

``dataclasses`` writes the source of each class's ``__init__``, ``__repr__``, ``__eq__``,
``__hash__``, ``__setattr__`` and ``__delattr__`` and compiles it with ``exec``, six compiles
a frozen class; the ~23 classes a render imports spent ~45-65 ms of its start-up compiling
(docs/performance.md, start-up). ``install()`` has the ``dataclasses`` module's ``exec`` look
the source text up in a table of compiled code first (marshal, as Python's own ``.pyc``
files): the same text compiled the same way is the same code, so every class is the class
``dataclasses`` makes, and a text not in the table is compiled as before, and added.

Only for a ``raytrace`` command run as its process (cli/main.py): a program importing raytrace
keeps the standard library as it is. The table is ``code/dataclasses-<tag>-<command>.bin`` in
the cache folder (io/cache.py), one per command (a compare's 24 texts are read without a
render's 130 and those of other versions: the table is read whole, ~20 us a text), of this
interpreter's version only (a header with ``sys.version`` and a
CRC-32 of the rest: a damaged, truncated or foreign file is ignored and rewritten), written
when a process compiled something new, to a temporary file renamed over it (concurrent
processes leave one complete table). Off with the caches (``RAYTRACE_NO_CACHE``,
``--no-cache``). Any error of the cache only costs the compiles.
"""

from __future__ import annotations

import builtins
import marshal
import os
import sys
import zlib

from .. import config

_HEADER = f"raytrace dataclass code 1\n{sys.version}\n".encode()
_codes: dict[str, object] = {}     # source text -> its code object
_used: set[str] = set()            # the texts this process executed
_added = 0                         # texts compiled here, not in the table read
_path: str | None = None


def install(command: str = "") -> bool:
    """Have ``dataclasses`` compile through ``command``'s table (read now); whether it was
    installed (not with the caches off). A ``dataclasses`` that called no ``exec`` of its
    module's globals would simply not use it."""
    global _path
    import dataclasses

    from ..io import cache

    if not cache.enabled():
        return False
    name = "-".join(filter(None, ("dataclasses", sys.implementation.cache_tag, command)))
    _path = os.path.join(cache.cache_folder(), "code", f"{name}.bin")
    _codes.update(_read(_path))
    dataclasses.exec = _exec
    return True


def _exec(source, globals=None, locals=None, /):
    """builtins.exec, a source text compiled once (the text is the key)."""
    global _added
    if type(source) is str:
        code = _codes.get(source)
        if code is None:
            code = _codes[source] = compile(source, "<string>", "exec", dont_inherit=True)
            _added += 1
        _used.add(source)
        source = code
    return builtins.exec(source, globals, locals)


def save() -> None:
    """Write the table if this process compiled texts it did not have: all it had and these,
    or, past config.CODE_CACHE_MAX_TEXTS (classes of older versions pile up), this process's
    texts only."""
    global _added
    if not _added or _path is None:
        return
    table = (_codes if len(_codes) <= config.CODE_CACHE_MAX_TEXTS
             else {text: _codes[text] for text in _used})
    try:
        body = marshal.dumps(table)
        from ..io.atomic import atomic_output

        os.makedirs(os.path.dirname(_path), exist_ok=True)
        with atomic_output(_path) as tmp:
            with open(tmp, "wb") as f:
                f.write(_HEADER + zlib.crc32(body).to_bytes(4, "little") + body)
        _added = 0
    except Exception:   # a read-only or full cache folder: the next process compiles again
        pass


def _read(path: str) -> dict:
    """The table in ``path``, or {} (missing, damaged, another Python's)."""
    try:
        with open(path, "rb") as f:
            data = f.read()
    except OSError:
        return {}
    n = len(_HEADER)
    if not data.startswith(_HEADER) or len(data) < n + 4:
        return {}
    body = data[n + 4:]
    if zlib.crc32(body) != int.from_bytes(data[n:n + 4], "little"):
        return {}
    try:
        table = marshal.loads(body)
    except (ValueError, EOFError, TypeError):
        return {}
    if not isinstance(table, dict):
        return {}
    code_type = type(_read.__code__)
    return {k: v for k, v in table.items() if type(k) is str and type(v) is code_type}
