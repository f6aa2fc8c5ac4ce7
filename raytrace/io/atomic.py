"""Atomic file output: write to a temporary file beside the target, rename when complete.

A reader (or a ``--resume``) never sees a truncated file: the target either does not exist or
is complete, because ``os.replace`` within one folder is atomic on POSIX and Windows.
"""

from __future__ import annotations

import contextlib
import os
from typing import TYPE_CHECKING

from ..errors import OutputError

if TYPE_CHECKING:
    from pathlib import Path


@contextlib.contextmanager
def atomic_output(path: str | Path):
    """Yield a temporary path next to ``path`` (same extension, so format-by-extension writers
    such as OpenImageIO pick the same format); rename it to ``path`` when the block succeeds,
    delete it when the block raises (KeyboardInterrupt included). With os.path, not pathlib:
    pathlib's import (urllib.parse, ipaddress) was ~10 ms of a compare's start-up."""
    path = os.fspath(path)
    os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
    tmp = _new_temp(path)
    try:
        yield tmp
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def write_text(path: str | Path, text: str) -> None:
    """Write a UTF-8 text file atomically."""
    with atomic_output(path) as tmp:
        with open(tmp, "w", encoding="utf-8") as f:
            f.write(text)


def _new_temp(path: str) -> str:
    """A new empty file beside ``path``, created with the umask's permissions (mkstemp's
    would be owner-only, and the renamed output would keep them)."""
    folder, name = os.path.split(path)
    stem, suffix = os.path.splitext(name)
    for _ in range(100):
        # os.urandom, not secrets: that module's import (hmac, OpenSSL, random) is 10-25 ms
        tmp = os.path.join(folder, f".{stem}.{os.getpid()}.{os.urandom(4).hex()}.tmp{suffix}")
        try:
            os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))
            return tmp
        except FileExistsError:
            continue
        except BaseException:
            # Ctrl-C is raised between bytecodes, so it can land after the file was made and
            # before atomic_output's cleanup covers it: the file is removed here
            with contextlib.suppress(OSError):
                os.unlink(tmp)
            raise
    raise OutputError("cannot create a temporary file for this output", path)
