"""The set-up cache's size limit (io/cache.py): least recently used entries go first, down
to config.CACHE_PRUNE_TO of the limit; hits mark their entries used; a bad limit is one line,
exit 2."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from raytrace import config, geometry, mesh_cache
from raytrace.errors import InputError
from raytrace.io import cache
from raytrace.scene.model import Object

MESHES = Path(__file__).resolve().parent.parent / "scenes" / "meshes"
DAY = 86400.0


def make(root: Path, folder: str, name: str, size: int, age_days: float) -> Path:
    path = root / folder / name
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(b"x" * size)
    t = time.time() - age_days * DAY
    os.utime(path, (t, t))
    return path


def names(root: Path) -> set[str]:
    return {f"{p.parent.name}/{p.name}" for p in root.rglob("*") if p.is_file()}


def test_the_oldest_entries_go_first_down_to_the_prune_share(tmp_path):
    # 10 entries of 100 bytes across the three folders, entry i i days old: 1000 bytes against
    # a limit of 600 prunes to 0.75 * 600 = 450, so the 6 oldest (i = 4..9) go, whatever folder
    folders = ("meshes", "packed", "scenes")
    for i in range(10):
        make(tmp_path, folders[i % 3], f"e{i}.entry", 100, age_days=i)
    assert cache.prune(tmp_path, 600) == 600
    assert names(tmp_path) == {f"{folders[i % 3]}/e{i}.entry" for i in range(4)}
    assert config.CACHE_PRUNE_TO == 0.75


def test_nothing_goes_under_the_limit_or_without_one(tmp_path):
    for i in range(4):
        make(tmp_path, "meshes", f"e{i}.mesh", 100, age_days=i)
    before = names(tmp_path)
    assert cache.prune(tmp_path, 400) == 0              # at the limit: kept
    assert cache.prune(tmp_path, 0) == 0                # 0: no limit
    assert names(tmp_path) == before
    assert cache.prune(tmp_path, 399) == 200            # one byte over: down to 299
    assert names(tmp_path) == {"meshes/e0.mesh", "meshes/e1.mesh"}


def test_other_folders_and_writes_in_progress_are_left_alone(tmp_path):
    kept = {make(tmp_path, "kernels", "k.so", 1000, 30), make(tmp_path, "code", "t.bin", 1000, 30),
            make(tmp_path, "meshes", ".e.123.abcd.tmp.mesh", 1000, 0.01)}     # being written
    stale = make(tmp_path, "packed", ".p.99.beef.tmp.pack", 1000, 2)           # a crashed write
    entry = make(tmp_path, "meshes", "e.mesh", 10, 5)
    (tmp_path / "scenes" / "sub").mkdir(parents=True)
    assert cache.prune(tmp_path, 100) == 1000           # only the stale temporary file
    assert not stale.exists() and entry.exists() and all(p.exists() for p in kept)


def test_a_hit_marks_its_entry_used_so_a_newer_unused_one_goes_first(tmp_path, monkeypatch):
    monkeypatch.setenv("RAYTRACE_CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(mesh_cache, "stats", dict.fromkeys(mesh_cache.stats, 0))
    old = Object(shape="mesh", mesh=str(MESHES / "suzanne.obj"), key="objects[0]")
    geometry.build_object_cached(old)
    (entry,) = (tmp_path / "meshes").glob("*.mesh")
    t = time.time() - 10 * DAY
    os.utime(entry, (t, t))
    size = entry.stat().st_size
    newer = make(tmp_path, "meshes", "unused.mesh", size, age_days=1)
    geometry.build_object_cached(old)                   # a hit: used now
    assert mesh_cache.stats["hits"] == 1
    assert time.time() - entry.stat().st_mtime < 60
    mtime = entry.stat().st_mtime
    geometry.build_object_cached(old)                   # within CACHE_TOUCH_S: no second utime
    assert entry.stat().st_mtime == mtime
    cache.prune(tmp_path, 3 * size // 2)              # 2 entries over 1.5: down to 1.125
    assert entry.exists() and not newer.exists()


def test_a_write_over_the_limit_prunes(tmp_path, monkeypatch):
    monkeypatch.setenv("RAYTRACE_CACHE_DIR", str(tmp_path))
    monkeypatch.setenv("RAYTRACE_CACHE_LIMIT", "40K")
    monkeypatch.setattr(mesh_cache, "stats", dict.fromkeys(mesh_cache.stats, 0))
    stale = [make(tmp_path, "packed", f"old{i}.pack", 10_000, age_days=3 + i) for i in range(4)]
    geometry.build_object_cached(Object(shape="sphere", subdivisions=1, key="objects[0]"))
    (entry,) = (tmp_path / "meshes").glob("*.mesh")
    size = entry.stat().st_size
    # 40,000 + the entry over 40,960 prunes to 30,720, the oldest first: two stale entries go
    # for an entry of 960 to 10,720 bytes
    assert 960 < size < 10_720
    assert [p.exists() for p in stale] == [True, True, False, False]
    assert entry.exists()


@pytest.mark.parametrize("text, expected", [("", config.CACHE_LIMIT_BYTES), ("0", 0),
                                            ("123", 123), ("500M", 500 << 20), ("1.5g", 3 << 29),
                                            ("4GiB", 4 << 30), ("10 KB", 10 << 10)])
def test_the_limit_reads_sizes(monkeypatch, text, expected):
    monkeypatch.setenv("RAYTRACE_CACHE_LIMIT", text)
    assert cache.limit() == expected


@pytest.mark.parametrize("text", ["abc", "-1", "1e9", "inf", "4X"])
def test_a_bad_limit_names_the_variable(monkeypatch, tmp_path, text):
    monkeypatch.setenv("RAYTRACE_CACHE_LIMIT", text)
    with pytest.raises(InputError, match=r"^RAYTRACE_CACHE_LIMIT: .* is not a size"):
        cache.limit()
    assert cache.prune(tmp_path) == 0                   # never raises


def test_a_bad_limit_stops_a_render_with_one_line_and_no_output(tmp_path):
    scene = tmp_path / "s.yaml"
    scene.write_text("camera: {position: [0, 0, 3], look_at: [0, 0, 0]}\n"
                     "image: {width: 8, height: 8}\nobjects: [{shape: sphere}]\n")
    out = tmp_path / "out.png"
    env = dict(os.environ, RAYTRACE_CACHE_DIR=str(tmp_path / "cache"),
               RAYTRACE_CACHE_LIMIT="2 gigs", RAYTRACE_AOT="0")
    proc = subprocess.run([sys.executable, "-m", "raytrace", "render", str(scene), "-o", str(out)],
                          capture_output=True, text=True, timeout=120, env=env)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "RAYTRACE_CACHE_LIMIT: '2 gigs' is not a size" in lines[0]
    assert not out.exists() and not (tmp_path / "cache" / "meshes").exists()


def test_writes_scan_the_folder_at_most_once_per_interval(tmp_path, monkeypatch):
    monkeypatch.setenv("RAYTRACE_CACHE_DIR", str(tmp_path))
    monkeypatch.setenv("RAYTRACE_CACHE_LIMIT", "1000")
    first = make(tmp_path, "meshes", "a.mesh", 2000, age_days=2)
    assert cache.after_write() == 2000 and not first.exists()     # no stamp yet: a scan
    second = make(tmp_path, "meshes", "b.mesh", 2000, age_days=1)
    assert cache.after_write() == 0 and second.exists()           # scanned just now
    t = time.time() - config.CACHE_PRUNE_EVERY_S - 1
    os.utime(tmp_path / ".pruned", (t, t))
    assert cache.after_write() == 2000 and not second.exists()
