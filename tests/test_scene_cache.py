"""scene/documents.py: parsed scene files cached as JSON, keyed by the file's bytes; entries that
are corrupt, truncated or of another key are parsed again, never used."""

from __future__ import annotations

import datetime

import pytest

from raytrace.errors import InputError
from raytrace.scene import documents
from raytrace.scene.validate import read_yaml

SCENE = """\
camera: {position: [0, 1, 4], look_at: [0, 0.5, 0], fov: 40}
image: {width: 32, height: 24, background: [0.02, 0.02, 0.03]}
lights: [{type: directional, direction: [-0.6, -1.0, -0.5], shadows: true}]
materials: {red: {diffuse: [0.8, 0.1, 0.1], specular: 0.5, exponent: 64}}
objects:
  - {shape: sphere, center: [0, 0.5, 0], radius: 0.5, material: red}
# YAML 1.1: 1e6 is a string, 1.0e+6 a float
notes: {a: 1e6, b: 1.0e+6, c: 0x1F, d: yes, e: null, f: "ünïcode"}
"""


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("RAYTRACE_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.delenv("RAYTRACE_NO_CACHE", raising=False)
    for k in documents.stats:
        monkeypatch.setitem(documents.stats, k, 0)
    return tmp_path / "cache" / "scenes"


def never():
    raise AssertionError("parsed although cached")


def entry(cache):
    (path,) = cache.glob("*.json")
    return path


def test_a_second_read_is_the_same_document_without_parsing(tmp_path, cache):
    import yaml

    scene = tmp_path / "s.yaml"
    scene.write_text(SCENE, encoding="utf-8")
    first = read_yaml(scene)
    assert first == yaml.safe_load(SCENE) and documents.stats["misses"] == 1
    assert first["notes"] == {"a": "1e6", "b": 1e6, "c": 31, "d": True, "e": None,
                              "f": "ünïcode"}
    again = documents.load(scene.read_bytes(), never)
    assert again == first and documents.stats["hits"] == 1
    # the same types, not only equal values (1 == 1.0 == True)
    assert [type(v) for v in again["notes"].values()] == [str, float, int, bool, type(None), str]
    assert again is not first


@pytest.mark.parametrize("damage", ["flip", "truncate", "header", "key", "empty"])
def test_a_damaged_entry_is_parsed_again_and_rewritten(tmp_path, cache, damage):
    scene = tmp_path / "s.yaml"
    scene.write_text(SCENE, encoding="utf-8")
    doc = read_yaml(scene)
    path = entry(cache)
    raw = path.read_bytes()
    head, body = raw.split(b"\n", 1)
    at = body.index(b"0.8")                  # a digit flipped: still valid JSON, another value
    damaged = {"flip": head + b"\n" + body[:at] + b"0.9" + body[at + 3:],
               "truncate": raw[:-7],
               "header": raw.replace(b"RTSCENE 1", b"RTSCENE 9", 1),
               "key": raw.replace(path.stem.encode(), b"0" * 64, 1),
               "empty": b""}[damage]
    path.write_bytes(damaged)
    assert read_yaml(scene) == doc and documents.stats["rebuilt"] == 1
    assert path.read_bytes() == raw                       # rewritten whole
    assert documents.load(scene.read_bytes(), never) == doc


def test_another_file_content_is_another_entry(tmp_path, cache):
    scene = tmp_path / "s.yaml"
    scene.write_text(SCENE, encoding="utf-8")
    read_yaml(scene)
    scene.write_text(SCENE.replace("radius: 0.5", "radius: 0.25"), encoding="utf-8")
    assert read_yaml(scene)["objects"][0]["radius"] == 0.25
    assert len(list(cache.glob("*.json"))) == 2 and documents.stats["misses"] == 2


def test_documents_json_cannot_hold_are_parsed_every_time(tmp_path, cache):
    scene = tmp_path / "s.yaml"
    for text, value in (("when: 2001-12-14\n", {"when": datetime.date(2001, 12, 14)}),
                        ("1: one\n", {1: "one"}), ("x: .inf\n", {"x": float("inf")})):
        scene.write_text(text)
        assert read_yaml(scene) == value and read_yaml(scene) == value
    assert not cache.exists() or not list(cache.glob("*.json"))
    assert documents.stats["hits"] == 0


def test_no_cache_and_bad_yaml(tmp_path, cache, monkeypatch):
    scene = tmp_path / "s.yaml"
    scene.write_text(SCENE)
    monkeypatch.setenv("RAYTRACE_NO_CACHE", "1")
    assert read_yaml(scene)["image"]["width"] == 32
    assert not cache.exists()
    monkeypatch.delenv("RAYTRACE_NO_CACHE")
    scene.write_text("lights: [oops\nobjects: []\n")
    with pytest.raises(InputError) as err:
        read_yaml(scene)
    assert err.value.file == str(scene) and err.value.key == "line 2"
    assert not cache.exists() or not list(cache.glob("*.json"))      # nothing stored


def test_an_unwritable_cache_only_costs_the_parse(tmp_path, monkeypatch):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    monkeypatch.setenv("RAYTRACE_CACHE_DIR", str(blocker))
    scene = tmp_path / "s.yaml"
    scene.write_text(SCENE)
    assert read_yaml(scene)["image"]["height"] == 24
