"""mesh_cache.files_digest: a mesh file's digest remembered by the stat signatures of it and of
the files it names, so a warm render reads and hashes none of them; any change of a file
(content, even with its modification time put back) or a file that appears is a new digest."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from raytrace import mesh_cache

OBJ = "mtllib a.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nusemtl m\nf 1 2 3\n"
MTL = "newmtl m\nKd 1 1 1\nmap_Kd tex.png\n"


@pytest.fixture
def files(tmp_path, monkeypatch):
    monkeypatch.setenv("RAYTRACE_CACHE_DIR", str(tmp_path / "cache"))
    (tmp_path / "a.obj").write_text(OBJ)
    (tmp_path / "a.mtl").write_text(MTL)
    # settled: changed long enough ago to be remembered (RACY_SECONDS)
    old = os.stat(tmp_path / "a.obj").st_mtime_ns - 10**10
    for name in ("a.obj", "a.mtl"):
        os.utime(tmp_path / name, ns=(old, old))
    monkeypatch.setattr(mesh_cache, "_signature", _aged(mesh_cache._signature))
    return tmp_path


def _aged(signature):
    """Signatures whose change time is moved back like the modification time (os.utime cannot
    set ctime), so that the files count as settled; the real ctime still takes part."""
    def aged(path):
        sig = signature(path)
        return None if sig is None else [sig[0], sig[1], sig[2] - 10**10, *sig[3:]]
    return aged


def memos(cache: Path):
    return sorted((cache / "meshes" / "stat").glob("*.json"))


def fresh(path: Path) -> str:
    """The digest computed from the bytes, with no memo."""
    for memo in memos(path.parent / "cache"):
        memo.unlink()
    return mesh_cache.files_digest(path)


def test_a_remembered_digest_reads_no_file(files, monkeypatch):
    obj = files / "a.obj"
    first = mesh_cache.files_digest(obj)
    assert len(memos(files / "cache")) == 1
    real = Path.read_bytes

    def memo_reads_only(self):
        assert "stat" in self.parts, f"read {self}"
        return real(self)

    monkeypatch.setattr(Path, "read_bytes", memo_reads_only)
    monkeypatch.setattr(Path, "read_text", memo_reads_only)
    assert mesh_cache.files_digest(obj) == first


@pytest.mark.parametrize("change", ["obj content, same size and mtime", "mtl content",
                                    "texture appears", "obj replaced by a rename"])
def test_every_change_is_a_new_digest(files, change):
    obj = files / "a.obj"
    before = mesh_cache.files_digest(obj)
    if change.startswith("obj content"):
        st = os.stat(obj)
        obj.write_text(OBJ.replace("v 1 0 0", "v 2 0 0"))     # same length
        os.utime(obj, ns=(st.st_atime_ns, st.st_mtime_ns))    # mtime put back; ctime moves
        assert os.stat(obj).st_size == st.st_size
    elif change == "mtl content":
        (files / "a.mtl").write_text(MTL.replace("Kd 1 1 1", "Kd 1 0 0"))
    elif change == "texture appears":
        (files / "tex.png").write_bytes(b"png")
    else:
        (files / "b.obj").write_text(OBJ.replace("f 1 2 3", "f 1 3 2"))
        os.replace(files / "b.obj", obj)
    after = mesh_cache.files_digest(obj)
    assert after != before and after == fresh(obj)


def test_recent_files_and_damaged_memos_are_not_trusted(tmp_path, monkeypatch):
    monkeypatch.setenv("RAYTRACE_CACHE_DIR", str(tmp_path / "cache"))
    obj = tmp_path / "a.obj"
    obj.write_text(OBJ)                                  # just written: racy, not remembered
    digest = mesh_cache.files_digest(obj)
    assert memos(tmp_path / "cache") == []
    (tmp_path / "a.mtl").write_text(MTL)
    assert mesh_cache.files_digest(obj) != digest        # the MTL that appeared counts
    # a memo with a wrong digest field, or garbage, is ignored
    memo = tmp_path / "cache" / "meshes" / "stat" / "x.json"
    memo.parent.mkdir(parents=True)
    for text in ("{", '{"format": 3}', "[]"):
        memo.write_text(text)
        assert mesh_cache._remembered(memo, obj) is None
