"""The set-up cache: built meshes on disk, so a second render of a mesh skips parsing and normals.

What is cached is geometry.build_object's result for one scene object: the world-space
``TriangleMesh`` (parsed, transformed, degenerate triangles dropped, face and shading normals,
file materials), every field of it, whatever fields it has (arrays are stored raw, the rest as
tagged JSON). It is cached after the transform because welding, the degenerate-triangle test
and the normals all work in world space (averaged normals change under a non-uniform scale).

The key (``entry_key``) is a hash of everything the result depends on: the mesh file's bytes,
those of the files it references (an OBJ's MTL files and their texture maps, a glTF's buffers
and images; a missing one counts too), the object's settings (shape, transform, normals mode,
weighting, crease angle, whether the scene names a material, the file's path), the cache format,
the raytrace version and the source of the package's modules (so an edited checkout never
reads an entry an older build wrote). The object's key path and material name are not
part of it: they are set on the loaded mesh.

Where: ``RAYTRACE_CACHE_DIR``, else ``$XDG_CACHE_HOME/raytrace``, else ``~/.cache/raytrace``
(``meshes/`` inside). Off with ``RAYTRACE_NO_CACHE=1``, ``raytrace ... --no-cache`` or
``set_enabled(False)``. An entry is a header (magic, format, lengths, a CRC-32 of the rest)
then JSON then the arrays: one that is truncated, corrupt, of another format or of another
key is rebuilt and rewritten, never used. Entries are written to a temporary file and renamed
(atomic.py), so processes writing the same entry at once leave one complete entry. Any error
of the cache itself (a read-only folder, a full disk) only costs the rebuild.

The scene's packed geometry (surface.PackedGeometry: the meshes concatenated, with their
triangle records in Embree's frame) is an entry of the same kind in ``packed/`` (packed_key,
read_packed, write_packed), keyed by the entry keys of the scene's objects and the material
names; a hit reads no mesh entry. Entries are mapped into memory, not read (``_read``).
"""

from __future__ import annotations

import dataclasses
import importlib
import json
import logging
import mmap
import os
import re
import struct
import threading
import time
import weakref
import zlib
from pathlib import Path

import numpy as np

from .io import cache
from .io.digest import blake2b

FORMAT = 3                  # 3: the files' digest remembered by stat (files_digest)
_MAGIC = b"RTMESHC\0"
_HEADER = struct.Struct("<8sIQQI")  # magic, format, JSON bytes, array bytes, CRC-32 of the rest
_ALIGN = 64
# shapes cheaper to build than to look up
_UNCACHED_SHAPES = ("plane",)

log = logging.getLogger("raytrace")

stats = {"hits": 0, "misses": 0, "rebuilt": 0, "unwritable": 0,   # counts, for tests and --stats
         "packed hits": 0, "packed misses": 0, "packed rebuilt": 0}
_enabled = True


def set_enabled(enabled: bool) -> None:
    """Turn the cache on or off for this process and the processes it starts."""
    global _enabled
    _enabled = bool(enabled)
    if enabled:
        os.environ.pop("RAYTRACE_NO_CACHE", None)
    else:
        os.environ["RAYTRACE_NO_CACHE"] = "1"


def enabled() -> bool:
    return _enabled and cache.enabled()


def cache_dir() -> Path:
    """The cache folder (io/cache.py): RAYTRACE_CACHE_DIR, else $XDG_CACHE_HOME/raytrace, else
    ~/.cache/raytrace."""
    return cache.cache_dir()


def build(obj, scene_file: str, builder):
    """``builder(obj, scene_file)`` (geometry.build_object), through the cache."""
    if not enabled():
        return builder(obj, scene_file)
    if obj.shape in _UNCACHED_SHAPES:
        with _Capture() as captured:
            mesh = builder(obj, scene_file)
        # its settings make it: noted for the packed geometry's entry
        return _remember(mesh, entry_key(obj),
                         [_template(m, scene_file, obj.key) for m in captured.messages])
    if obj.shape == "mesh" and not Path(obj.mesh).is_file():
        return builder(obj, scene_file)              # the builder reports it
    cache.limit()                   # a bad RAYTRACE_CACHE_LIMIT stops the command here
    try:
        key = entry_key(obj)
    except OSError:
        return builder(obj, scene_file)
    path = cache_dir() / "meshes" / f"{key}.mesh"
    found = _read(path, key)
    if found is not None:
        mesh, messages = found
        stats["hits"] += 1
        for template in messages:                    # the build's warnings, for this object
            log.warning("%s", _fill(template, scene_file, obj.key))
        return _remember(dataclasses.replace(mesh, material=obj.material, key=obj.key), key,
                         messages)
    stats["rebuilt" if path.exists() else "misses"] += 1
    with _Capture() as captured:
        mesh = builder(obj, scene_file)
    messages = [_template(m, scene_file, obj.key) for m in captured.messages]
    _write(path, key, mesh, messages)
    return _remember(mesh, key, messages)


def packed_key(scene) -> str | None:
    """The key of the scene's packed-geometry entry: the entry keys of its objects (what each
    mesh is made of: its file, settings and the package's source, surface.py's and accel.py's
    included; a plane's, its settings), in order, each object's material name and the order of
    the scene's materials (which fix the material table's indices, file materials following
    from the keys). None without one: the cache off, a mesh file missing (the build reports
    it)."""
    if not enabled() or not scene.objects:
        return None
    cache.limit()                   # a bad RAYTRACE_CACHE_LIMIT stops the command here
    keys = []
    for obj in scene.objects:
        if obj.shape == "mesh" and not Path(obj.mesh).is_file():
            return None
        try:
            keys.append(entry_key(obj))
        except OSError:
            return None
    return _hash(json.dumps([FORMAT, "packed", keys, [o.material for o in scene.objects],
                             list(scene.materials)]).encode()).hexdigest() + ":" + ",".join(keys)


def read_packed(scene, key: str):
    """``(meshes, geometry)`` of the scene's valid packed-geometry entry, else None: ``geometry``
    the surface.PackedGeometry that ``from_meshes`` made, ``meshes`` one PackedMesh per object
    (what the rest of the set-up reads of a mesh, views of the packed arrays), so that a hit
    reads no mesh entry at all. The build's warnings are said again, for each object."""
    name, _, _ = key.partition(":")
    path = cache_dir() / "packed" / f"{name}.pack"
    found = _read(path, name)
    try:
        value = found[0] if found is not None else None
        geometry, offsets = value["geometry"], value["vertex_offsets"]
        per_object = list(zip(value["file_materials"], value["textures"], value["messages"],
                              strict=True))
        if len(per_object) != len(scene.objects) or len(offsets) != len(per_object) + 1:
            raise ValueError("another scene")
    except (TypeError, KeyError, ValueError):
        stats["packed rebuilt" if path.exists() else "packed misses"] += 1
        return None
    stats["packed hits"] += 1
    meshes = []
    for i, (obj, (file_materials, textures, messages)) in enumerate(zip(
            scene.objects, per_object, strict=True)):
        for template in messages:
            log.warning("%s", _fill(template, scene.path, obj.key))
        v0, v1 = int(offsets[i]), int(offsets[i + 1])
        p0 = int(geometry.prim_offset[i])
        p1 = int(geometry.prim_offset[i + 1]) if i + 1 < len(per_object) else len(geometry.faces)
        faces = np.empty((p1 - p0, 3), np.uint32)       # Embree's index type: not copied again
        np.subtract(geometry.faces[p0:p1], v0, out=faces, casting="unsafe")
        meshes.append(PackedMesh(geometry.vertices[v0:v1], faces, file_materials, textures,
                                 obj.material, obj.key))
    return meshes, geometry


def write_packed(scene, key: str, meshes, geometry) -> None:
    """Store ``geometry`` (PackedGeometry.from_meshes of ``meshes``, the meshes of ``scene``
    that build made) as the scene's packed-geometry entry ``key`` (packed_key), with what
    read_packed needs of each mesh. Not when a mesh is not the one its key names (built
    without the cache, or its file changed since the key was taken)."""
    name, _, keys = key.partition(":")
    made = [_KEYS.get(id(m), (None, None, None)) for m in meshes]
    if [k for ref, k, _ in made] != keys.split(",") or any(
            ref is None or ref() is not m for (ref, _, _), m in zip(made, meshes, strict=True)):
        return
    value = {"geometry": geometry,
             "vertex_offsets": np.cumsum([0] + [len(m.vertices) for m in meshes], dtype=np.int64),
             "file_materials": tuple(tuple(m.file_materials) for m in meshes),
             "textures": tuple(dict(getattr(m, "textures", {}) or {}) for m in meshes),
             "messages": tuple(tuple(t) for _, _, t in made)}
    _write(cache_dir() / "packed" / f"{name}.pack", name, value, [])


class PackedMesh:
    """One object of a packed-geometry hit, as the set-up after packing reads it: ``vertices``
    (V, 3) float64 and ``faces`` (F, 3) uint32 into them (Embree's build), ``file_materials``
    (the material table), ``textures`` (textures.color_table), ``material`` and ``key``."""

    __slots__ = ("vertices", "faces", "file_materials", "textures", "material", "key")

    def __init__(self, vertices, faces, file_materials, textures, material, key):
        self.vertices, self.faces = vertices, faces
        self.file_materials, self.textures = file_materials, textures
        self.material, self.key = material, key


# id(mesh) -> (a weak reference to the mesh, its entry key, its build's warning templates), for
# the meshes build returned
_KEYS: dict[int, tuple] = {}


def _remember(mesh, key: str, messages=()):
    """``mesh``, noted as made by the entry ``key`` with the warnings ``messages`` (templates),
    while it lives."""
    ident = id(mesh)

    def forget(ref):
        if _KEYS.get(ident, (None,))[0] is ref:
            del _KEYS[ident]

    _KEYS[ident] = (weakref.ref(mesh, forget), key, tuple(messages))
    return mesh


# --------------------------------------------------------------------------------------------
# The key
# --------------------------------------------------------------------------------------------

def _hash(data: bytes = b""):
    """Keys name contents: BLAKE2b-256, faster than SHA-256 (the entry's own check is CRC-32,
    which PNG and zip use against truncation and corruption)."""
    return blake2b(data, digest_size=32)


def entry_key(obj) -> str:
    """Hex BLAKE2b-256 of everything ``build_object(obj)`` depends on (module docstring)."""
    h = _hash()
    settings = {f.name: getattr(obj, f.name) for f in dataclasses.fields(obj) if f.name
                not in ("key", "mesh")}
    settings["material"] = bool(obj.material)        # a named material: no file materials
    # the file's place too: file materials and textures are named after it (the same bytes
    # elsewhere are another entry)
    settings["mesh"] = str(Path(obj.mesh).resolve()) if obj.mesh else ""
    h.update(json.dumps([FORMAT, _version(), _code_digest(), _encode_plain(settings)],
                        sort_keys=True).encode())
    if obj.shape == "mesh":
        h.update(files_digest(Path(settings["mesh"])).encode())
    return h.hexdigest()


def files_digest(path: Path) -> str:
    """Hex BLAKE2b-256 of a mesh file's bytes and of the files it refers to (referenced_files),
    remembered by their stat signatures (size, modification and change times, inode, device):
    while none of them changes, a second render reads and hashes none of them (12-15 ms for
    the bunny's 2.4 MB). Files changed within the last RACY_SECONDS are not remembered: a
    second change within the file system's clock granularity can keep all of the signature
    (git's "racily clean" entries)."""
    memo = cache_dir() / "meshes" / "stat" / f"{_hash(str(path).encode()).hexdigest()}.json"
    remembered = _remembered(memo, path)
    if remembered is not None:
        return remembered
    now = time.time_ns()
    signatures: dict[str, list | None] = {}
    signatures[str(path)] = _signature(path)             # before the read: a change after it
    data = path.read_bytes()                             # makes the memo's signature stale
    h = _hash(_hash(data).digest())
    for name, digest in sorted(referenced_files(path, data, signatures).items()):
        h.update(f"\0{name}\0{digest}".encode())
    digest = h.hexdigest()
    settled = now - int(RACY_SECONDS * 1e9)
    if all(sig is None or max(sig[1], sig[2]) < settled for sig in signatures.values()):
        try:
            from .io.atomic import write_text

            write_text(memo, json.dumps({"format": FORMAT, "path": str(path), "digest": digest,
                                         "files": sorted(signatures.items())}))
        except Exception as exc:  # noqa: BLE001 - the cache must never fail a render
            log.debug("mesh cache: cannot write %s: %s", memo, exc)
    return digest


RACY_SECONDS = 2.0


def _signature(path: Path) -> list | None:
    """[size, mtime_ns, ctime_ns, inode, device] of ``path``, None when it does not exist."""
    try:
        st = os.stat(path)
    except (FileNotFoundError, NotADirectoryError):
        return None
    return [st.st_size, st.st_mtime_ns, st.st_ctime_ns, st.st_ino, st.st_dev]


def _remembered(memo: Path, path: Path) -> str | None:
    """The digest ``memo`` holds for ``path`` when every file it lists has its signature still."""
    try:
        record = json.loads(memo.read_bytes())
        if record["format"] != FORMAT or record["path"] != str(path):
            return None
        for name, sig in record["files"]:
            if _signature(Path(name)) != sig:
                return None
        digest = record["digest"]
        return digest if isinstance(digest, str) and len(digest) == 64 else None
    except (OSError, ValueError, KeyError, TypeError):
        return None


def referenced_files(path: Path, data: bytes,
                     signatures: dict | None = None) -> dict[str, str]:
    """{name: BLAKE2b-256 or "missing"} of the files a mesh file refers to that change what it
    loads: an OBJ's ``mtllib`` files and every map those name; a glTF's buffer and image URIs.
    ``signatures`` gets each file's _signature, taken before it is read."""
    found: dict[str, str] = {}
    signatures = {} if signatures is None else signatures
    suffix = path.suffix.lower()
    # (the substring test first: the line-anchored regex over a 2.4 MB OBJ took 20-50 ms)
    if suffix == ".obj" and b"mtllib" in data:
        for m in re.finditer(rb"^[ \t]*mtllib[ \t]+([^\r\n#]+)", data, re.M):
            for name in _names(m.group(1).decode("utf-8", "replace")):
                mtl = path.parent / name
                digest = _digest(mtl, found, name, signatures)
                if digest != "missing":
                    _mtl_maps(mtl, found, name, signatures)
    elif suffix == ".gltf":
        try:
            doc = json.loads(data)
        except ValueError:
            return found
        for item in [*doc.get("buffers", []), *doc.get("images", [])]:
            uri = item.get("uri") if isinstance(item, dict) else None
            if isinstance(uri, str) and not uri.startswith("data:"):
                from urllib.parse import unquote
                _digest(path.parent / unquote(uri), found, uri, signatures)
    return found


def _mtl_maps(mtl: Path, found: dict, label: str, signatures: dict) -> None:
    text = mtl.read_text("utf-8", "replace")
    for line in text.splitlines():
        words = line.split("#", 1)[0].split()
        if len(words) >= 2 and (words[0].lower().startswith("map_")
                                or words[0].lower() in ("bump", "disp", "decal", "refl", "norm")):
            # options (-bm 1 ...) come first; the file name is last (or the rest, with spaces)
            for name in {words[-1], " ".join(words[1:])}:
                _digest(mtl.parent / name, found, f"{label}/{name}", signatures)


def _names(rest: str) -> set[str]:
    """The file names an ``mtllib`` line may mean: each word, and the whole (names with spaces)."""
    rest = rest.strip()
    return {rest, *rest.split()} if rest else set()


def _digest(path: Path, found: dict, label: str, signatures: dict) -> str:
    signatures[str(path)] = _signature(path)
    try:
        digest = _hash(path.read_bytes()).hexdigest() if path.is_file() else "missing"
    except OSError:
        digest = "missing"
    found[label] = digest
    return digest


_code = None


def _code_digest() -> str:
    global _code
    if _code is None:
        # every module of the package (about 1 ms): which of them shape a mesh changes as the
        # code grows (geometry, file materials, textures, scene types, config), and an edit
        # elsewhere costs one rebuild
        h = _hash()
        for path in sorted(Path(__file__).resolve().parent.glob("*.py")):
            try:
                h.update(path.name.encode() + b"\0" + path.read_bytes())
            except OSError:                          # unreadable: the version decides
                h.update(path.name.encode())
        _code = h.hexdigest()
    return _code


def _version() -> str:
    from . import __version__
    return __version__


# --------------------------------------------------------------------------------------------
# Entries: header, JSON, arrays
# --------------------------------------------------------------------------------------------

class _Uncacheable(Exception):
    """A value the entry format does not hold: the mesh is used, not cached."""


def _write(path: Path, key: str, mesh, messages: list[str]) -> None:
    arrays: list[np.ndarray] = []
    try:
        tree = _encode(mesh, arrays)
    except _Uncacheable as exc:
        log.debug("mesh cache: not cached (%s)", exc)
        return
    table, offset = [], 0
    for a in arrays:
        offset = -(-offset // _ALIGN) * _ALIGN
        table.append({"dtype": a.dtype.str, "shape": list(a.shape), "offset": offset})
        offset += a.nbytes
    header = json.dumps({"key": key, "arrays": table, "value": tree, "messages": messages}).encode()
    # arrays aligned in the file and in memory
    header += b" " * (-(_HEADER.size + len(header)) % _ALIGN)
    try:
        from .io.atomic import atomic_output

        with atomic_output(path) as tmp:
            with open(tmp, "wb") as f:
                # arrays straight from memory (no second copy of a large mesh); the header's
                # digest is filled in once the rest is written
                f.write(_HEADER.pack(_MAGIC, FORMAT, len(header), offset, 0))
                crc = zlib.crc32(header)
                f.write(header)
                at = 0
                for a, t in zip(arrays, table, strict=True):
                    pad = bytes(t["offset"] - at)
                    data = np.ascontiguousarray(a).reshape(-1).view(np.uint8)   # also 0-d, empty
                    for chunk in (pad, data):
                        crc = zlib.crc32(chunk, crc)
                        f.write(chunk)
                    at = t["offset"] + a.nbytes
                f.seek(0)
                f.write(_HEADER.pack(_MAGIC, FORMAT, len(header), offset, crc))
    except Exception as exc:  # noqa: BLE001 - the cache must never fail a render
        stats["unwritable"] += 1
        log.debug("mesh cache: cannot write %s: %s", path, exc)
        return
    cache.after_write()


def _read(path: Path, key: str):
    """(mesh, message templates) of a valid entry for ``key``, else None.

    The entry is mapped, not read: its arrays are views of the page cache's pages (a private
    mapping, copied on a write), where a read into new memory costs this short process a page
    fault per 4 KiB on top (the showcase's bunny: 1,430 faults and 12-15 ms against 41 and
    4-7 ms, CRC included). Entries are replaced by a rename, never rewritten in place, so a
    mapped entry's file keeps its bytes while it is in use."""
    try:
        with open(path, "rb") as f:
            buf = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_COPY)
            mtime = os.fstat(f.fileno()).st_mtime
    except (OSError, ValueError):                    # ValueError: an empty file
        return None
    size = len(buf)
    try:
        if size < _HEADER.size:
            raise ValueError("truncated header")
        magic, fmt, n_json, n_body, digest = _HEADER.unpack_from(buf)
        if magic != _MAGIC or fmt != FORMAT:
            raise ValueError("another format")
        if size != _HEADER.size + n_json + n_body:
            raise ValueError("wrong length")
        view = memoryview(buf)
        if zlib.crc32(view[_HEADER.size:]) != digest:
            raise ValueError("checksum mismatch")
        header = json.loads(bytes(view[_HEADER.size:_HEADER.size + n_json]))
        if header.get("key") != key:
            raise ValueError("another key")
        start = _HEADER.size + n_json
        arrays = []
        for t in header["arrays"]:
            dtype, shape = np.dtype(t["dtype"]), tuple(t["shape"])
            count = int(np.prod(shape, dtype=np.int64))
            if dtype.hasobject or t["offset"] + count * dtype.itemsize > n_body:
                raise ValueError("array out of bounds")
            arrays.append(np.frombuffer(buf, dtype, count, start + t["offset"]).reshape(shape))
        found = _decode(header["value"], arrays), list(header["messages"])
    except Exception as exc:                         # noqa: BLE001 - anything wrong: rebuild
        log.debug("mesh cache: %s: %s, rebuilding", path, exc)
        return None
    cache.touch(path, mtime)
    return found


def _encode(value, arrays: list):
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    if isinstance(value, np.ndarray):
        if value.dtype.hasobject:
            raise _Uncacheable("an object array")
        arrays.append(value)
        return {"$a": len(arrays) - 1}
    if isinstance(value, np.generic):
        arrays.append(np.asarray(value))
        return {"$s": len(arrays) - 1}
    if isinstance(value, tuple):
        return {"$t": [_encode(v, arrays) for v in value]}
    if isinstance(value, list):
        return [_encode(v, arrays) for v in value]
    if isinstance(value, dict) and all(isinstance(k, str) for k in value):
        return {"$d": {k: _encode(v, arrays) for k, v in value.items()}}
    if isinstance(value, Path):
        return {"$p": str(value)}
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        cls = type(value)
        if not cls.__module__.startswith("raytrace."):
            raise _Uncacheable(f"a {cls.__qualname__}")
        return {"$c": f"{cls.__module__}:{cls.__qualname__}",
                "f": {f.name: _encode(getattr(value, f.name), arrays)
                      for f in dataclasses.fields(value)}}
    raise _Uncacheable(f"a {type(value).__name__}")


def _decode(tree, arrays: list):
    if isinstance(tree, list):
        return [_decode(v, arrays) for v in tree]
    if not isinstance(tree, dict):
        return tree
    if "$a" in tree:
        return arrays[tree["$a"]]
    if "$s" in tree:
        return arrays[tree["$s"]][()]
    if "$t" in tree:
        return tuple(_decode(v, arrays) for v in tree["$t"])
    if "$d" in tree:
        return {k: _decode(v, arrays) for k, v in tree["$d"].items()}
    if "$p" in tree:
        return Path(tree["$p"])
    if "$c" in tree:
        module, _, name = tree["$c"].partition(":")
        if not module.startswith("raytrace."):
            raise ValueError(f"class {tree['$c']}")
        cls = importlib.import_module(module)
        for part in name.split("."):
            cls = getattr(cls, part)
        fields = {k: _decode(v, arrays) for k, v in tree["f"].items()}
        init = {f.name for f in dataclasses.fields(cls) if f.init}
        obj = cls(**{k: v for k, v in fields.items() if k in init})
        for k, v in fields.items():
            if k not in init:
                object.__setattr__(obj, k, v)
        return obj
    raise ValueError("unknown tag")


def _encode_plain(value):
    """JSON-able form of an object's settings (tuples, dataclasses), for the key."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: _encode_plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, (tuple, list)):
        return [_encode_plain(v) for v in value]
    if isinstance(value, dict):
        return {str(k): _encode_plain(v) for k, v in value.items()}
    if isinstance(value, (np.generic, np.ndarray)):
        return value.tolist()
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    return repr(value)


# --------------------------------------------------------------------------------------------
# The build's warnings, replayed on a hit
# --------------------------------------------------------------------------------------------

def _template(message: str, scene_file: str, key: str) -> str:
    if scene_file:
        message = message.replace(scene_file, "\0scene\0")
    return message.replace(key, "\0key\0") if key else message


def _fill(template: str, scene_file: str, key: str) -> str:
    return template.replace("\0scene\0", scene_file).replace("\0key\0", key)


class _Capture(logging.Handler):
    """The warnings this thread logs to the "raytrace" logger while the block runs."""

    def __init__(self):
        super().__init__(logging.WARNING)
        self.thread = threading.get_ident()
        self.messages: list[str] = []

    def emit(self, record):
        if record.thread == self.thread:
            self.messages.append(record.getMessage())

    def __enter__(self):
        log.addHandler(self)
        return self

    def __exit__(self, *exc):
        log.removeHandler(self)
        return False
