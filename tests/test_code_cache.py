"""The dataclasses' compiled methods kept between processes (raytrace/cli/code_cache.py): a class
made through the table is the class ``dataclasses`` makes; a second process compiles nothing
it has; a damaged, truncated or foreign table is ignored and rewritten; the caches off, no table."""

from __future__ import annotations

import builtins
import dataclasses
import os
import subprocess
import sys
from pathlib import Path

import pytest

from raytrace.cli import code_cache
from raytrace.testing.suite import CHECKOUT as ROOT


@pytest.fixture
def table(tmp_path, monkeypatch):
    """code_cache installed on a fresh table in tmp_path; dataclasses as it was afterwards."""
    monkeypatch.setenv("RAYTRACE_CACHE_DIR", str(tmp_path))
    monkeypatch.delenv("RAYTRACE_NO_CACHE", raising=False)
    monkeypatch.setattr(dataclasses, "exec", builtins.exec, raising=False)
    monkeypatch.setattr(code_cache, "_codes", {})
    monkeypatch.setattr(code_cache, "_used", set())
    monkeypatch.setattr(code_cache, "_added", 0)
    monkeypatch.setattr(code_cache, "_path", None)
    assert code_cache.install()
    return Path(code_cache._path)


def _make():
    @dataclasses.dataclass(frozen=True)
    class Light:
        """A test class: defaults, a default factory, a field left out of eq and repr."""

        kind: str
        colour: tuple = (1.0, 1.0, 1.0)
        tags: list = dataclasses.field(default_factory=list)
        note: str = dataclasses.field(default="", compare=False, repr=False)

    return Light


def _behaviour(cls):
    a, b, c = cls("spot", (0.5, 0.5, 0.5)), cls("spot", (0.5, 0.5, 0.5), note="x"), cls("point")
    with pytest.raises(dataclasses.FrozenInstanceError):
        a.kind = "point"
    with pytest.raises(TypeError):
        cls()
    return (repr(a), a == b, a == c, hash(cls("spot", (0.5,), None)) == hash(cls("spot", (0.5,),
                                                                             None)),
            c.colour, c.tags, [f.name for f in dataclasses.fields(cls)],
            repr(dataclasses.replace(a, kind="point")))


def test_a_class_through_the_table_is_the_class_dataclasses_makes(table, monkeypatch):
    made = _behaviour(_make())
    assert code_cache._added == 6          # __init__, __repr__, __eq__, __hash__, two setattrs
    code_cache.save()
    assert table.is_file()
    # a new process's view: the table read back, nothing compiled for the same class
    monkeypatch.setattr(code_cache, "_codes", code_cache._read(str(table)))
    monkeypatch.setattr(code_cache, "_added", 0)
    compiled = []
    monkeypatch.setattr(code_cache, "compile", lambda *a, **k: compiled.append(a) or compile(*a,
                                                                                           **k),
                        raising=False)
    again = _make()
    assert compiled == [] and code_cache._added == 0
    assert _behaviour(again) == made
    with monkeypatch.context() as m:         # and as without the table at all
        m.setattr(dataclasses, "exec", builtins.exec)
        assert _behaviour(_make()) == made
    assert made[0] == "_make.<locals>.Light(kind='spot', colour=(0.5, 0.5, 0.5), tags=[])"
    assert made[1:3] == (True, False)


@pytest.mark.parametrize("damage", ["byte", "truncated", "python", "not a dict"])
def test_a_damaged_or_foreign_table_is_ignored_and_rewritten(table, damage):
    _make()
    code_cache.save()
    data = table.read_bytes()
    if damage == "byte":
        data = data[:-10] + bytes([data[-10] ^ 0x40]) + data[-9:]
    elif damage == "truncated":
        data = data[:len(data) // 2]
    elif damage == "python":
        data = data.replace(sys.version.encode(), b"3.0.0 (another)", 1)
    else:
        import marshal
        import zlib

        body = marshal.dumps(["not", "a", "table"])
        data = code_cache._HEADER + zlib.crc32(body).to_bytes(4, "little") + body
    table.write_bytes(data)
    assert code_cache._read(str(table)) == {}
    code_cache._codes.clear()
    code_cache._added = 0
    code_cache._codes.update(code_cache._read(str(table)))
    _make()
    code_cache.save()
    assert len(code_cache._read(str(table))) == 6


def test_past_the_cap_only_this_process_texts_are_kept(table, monkeypatch):
    code_cache._codes.update({f"# stale {i}": compile("", "<string>", "exec") for i in range(5)})
    monkeypatch.setattr(code_cache.config, "CODE_CACHE_MAX_TEXTS", 8)
    _make()
    code_cache.save()
    kept = code_cache._read(str(table))
    assert len(kept) == 6 and not any(text.startswith("# stale") for text in kept)


def test_a_command_writes_the_table_once_and_not_with_the_caches_off(tmp_path):
    """Whole processes: ``raytrace --version`` never reads or writes it (no command module),
    ``raytrace compare`` writes it and a second one leaves it as it is (nothing new to
    compile); with RAYTRACE_NO_CACHE there is none."""
    import numpy as np

    from raytrace.io.png import write_png

    a = tmp_path / "a.png"
    write_png(a, np.full((8, 8, 3), 128, np.uint8))
    env = dict(os.environ, PYTHONPATH=str(ROOT), RAYTRACE_CACHE_DIR=str(tmp_path / "cache"))
    env.pop("RAYTRACE_NO_CACHE", None)
    run = [sys.executable, "-m", "raytrace"]
    tables = tmp_path / "cache" / "code"
    subprocess.run([*run, "--version"], env=env, check=True, capture_output=True)
    assert not tables.exists()
    for n in range(2):
        p = subprocess.run([*run, "compare", str(a), str(a)], env=env, capture_output=True,
                           text=True)
        assert p.returncode == 0 and "PASS" in p.stdout, p.stderr
        (table,) = tables.iterdir()
        if n == 0:
            first = table.stat()
    # compare's own table: its classes' texts (Comparison's fields), none of a render's
    assert table.name == f"dataclasses-{sys.implementation.cache_tag}-compare.bin"
    texts = code_cache._read(str(table))
    assert any("neighbourhood_at" in t for t in texts) and len(texts) < 60
    assert not any("tile_rays" in t for t in texts)
    assert (table.stat().st_mtime_ns, table.stat().st_ino) == (first.st_mtime_ns, first.st_ino)
    off = dict(env, RAYTRACE_NO_CACHE="1", RAYTRACE_CACHE_DIR=str(tmp_path / "off"))
    subprocess.run([*run, "compare", str(a), str(a)], env=off, check=True, capture_output=True)
    assert not (tmp_path / "off" / "code").exists()
