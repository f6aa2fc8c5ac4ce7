"""raytrace/io/dataclass_code.py: dataclasses' generated methods of raytrace's modules, compiled
once and served from a cache file; a damaged file is rebuilt, never used."""

from __future__ import annotations

import dataclasses
import sys
import types

import pytest

from raytrace.io import dataclass_code

SOURCE = '''
from dataclasses import dataclass, field

@dataclass(frozen=True)
class P:
    x: int
    y: tuple = (1,)
    z: list = field(default_factory=list, hash=False)
'''


def make(module_name: str):
    """Class P of SOURCE, made in a new module of that name (dataclasses reads its globals)."""
    module = types.ModuleType(module_name)
    sys.modules[module_name] = module
    try:
        exec(SOURCE, module.__dict__)
    finally:
        del sys.modules[module_name]
    return module.P


@pytest.fixture
def fresh(tmp_path, monkeypatch):
    """A new cache folder, no table loaded, compiles counted."""
    monkeypatch.setenv("RAYTRACE_CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(dataclass_code, "_table", None)
    monkeypatch.setattr(dataclass_code, "_new", 0)
    compiled = []

    def counting(*args, **kwargs):
        compiled.append(args[0])
        return compile(*args, **kwargs)

    monkeypatch.setattr(dataclass_code, "compile", counting, raising=False)
    return compiled


def behaviour(cls):
    a, b = cls(1), cls(1)
    with pytest.raises(dataclasses.FrozenInstanceError):
        a.x = 2
    return (repr(a), a == b, a == cls(2), hash(a) == hash(b), a.z is not b.z,
            [f.name for f in dataclasses.fields(cls)])


def test_a_class_from_the_cache_is_the_class_dataclasses_makes(fresh):
    assert dataclasses.exec is dataclass_code._exec          # installed by ``import raytrace``
    plain = make("elsewhere")                                  # not raytrace's: the built-in
    assert fresh == [] and not dataclass_code._load()
    first = make("raytrace._probe_first")
    methods = len(fresh)
    assert methods == 6          # __init__, __repr__, __eq__, __hash__, __setattr__, __delattr__
    dataclass_code._save()
    assert dataclass_code.path().is_file()
    dataclass_code._table = None                               # as a new process
    second = make("raytrace._probe_second")
    assert len(fresh) == methods                               # nothing compiled again
    assert behaviour(first) == behaviour(second) == behaviour(plain) == (
        "P(x=1, y=(1,), z=[])", True, False, True, True, ["x", "y", "z"])


@pytest.mark.parametrize("damage", ["truncated", "flipped", "magic", "not a dict"])
def test_a_damaged_cache_file_is_rebuilt_never_used(fresh, damage):
    make("raytrace._probe_a")
    dataclass_code._save()
    path = dataclass_code.path()
    data = bytearray(path.read_bytes())
    if damage == "truncated":
        data = data[:len(data) // 2]
    elif damage == "flipped":
        data[len(data) // 2] ^= 0x40
    elif damage == "magic":
        data[:8] = b"RTDCODE0"
    else:                                   # a valid header over another marshalled value
        import marshal
        import zlib
        body = marshal.dumps(["not", "a", "dict"])
        data = bytearray(data[:8] + zlib.crc32(body).to_bytes(4, "little") + body)
    path.write_bytes(bytes(data))
    dataclass_code._table = None
    assert dataclass_code._read() == {}
    fresh.clear()
    cls = make("raytrace._probe_b")
    assert len(fresh) == 6 and behaviour(cls)[0] == "P(x=1, y=(1,), z=[])"
    dataclass_code._save()                                     # and written whole again
    assert len(dataclass_code._read()) == 6


def test_a_file_past_its_size_keeps_the_texts_of_the_process_writing_it(fresh, monkeypatch):
    make("raytrace._probe_old")
    dataclass_code._save()
    old = set(dataclass_code._read())
    monkeypatch.setattr(dataclass_code, "_used", set())
    monkeypatch.setattr(dataclass_code, "MAX_ENTRIES", 8)
    module = types.ModuleType("raytrace._probe_q")
    sys.modules[module.__name__] = module
    try:                                           # other fields: other texts
        exec(SOURCE.replace("x: int", "w: int"), module.__dict__)
    finally:
        del sys.modules[module.__name__]
    dataclass_code._save()
    kept = set(dataclass_code._read())
    assert kept == dataclass_code._used and len(kept) == 6 and len(old | kept) > 8
    assert old - kept                              # the first process's own texts went


def test_nothing_is_written_once_the_caches_are_off(fresh, monkeypatch):
    """``--no-cache`` (mesh_cache.set_enabled(False): RAYTRACE_NO_CACHE) after the imports: the
    texts compiled are not written."""
    make("raytrace._probe_off")
    monkeypatch.setenv("RAYTRACE_NO_CACHE", "1")
    dataclass_code._save()
    assert not dataclass_code.path().exists()
