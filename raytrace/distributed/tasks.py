"""Frame tasks: what a worker runs (one frame of one job), and the worker's cache of prepared
scenes.

The unit of work is one frame (a plain render is a job of one frame), and a frame task carries
its scene (the parsed description, a few kB). A worker takes the prepared scene (meshes,
normals, Embree scene) from a cache local to its process, keyed by the scene's content: its
objects, materials and lights, and each mesh file's path, size and mtime (and those of files
beside it with the same name, e.g. an OBJ's .mtl). So a worker builds a scene once for all the
frames of it that it gets, and again only if something it depends on changed.
"""

from __future__ import annotations

import json
import os
import socket
import sys
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass
from hashlib import sha256
from pathlib import Path

import numpy as np

from .. import config
from ..errors import ClusterError, InputError
from ..io.images import OutputSettings
from ..pipeline.options import RenderOptions
from ..pipeline.prepare import Prepared, prepare
from ..pipeline.render import render
from ..scene.model import Scene
from ..turntables.orbit import TurntableSettings, render_frame


@dataclass(frozen=True)
class FrameTask:
    """Render frame ``frame`` of job ``job`` and write it to ``path`` (or return it)."""

    job: int
    frame: int                                  # turntable frame index; 0 for a single render
    scene: Scene                                # validated by the client, overrides applied
    turntable: TurntableSettings | None         # None: a single render
    options: RenderOptions
    path: str                                   # the output file
    output: OutputSettings = OutputSettings()   # how it is written
    gather: bool = False                        # return the pixels instead of writing them
    marker: str = ""                            # the run marker (see _RunMarker)
    token: str = ""


@dataclass
class FrameResult:
    job: int
    frame: int
    path: str
    error: str | None = None                    # the one-line error of a bad scene
    kept: bool = False                          # already written in this run (a re-run task)
    worker: str = ""                            # host:pid that rendered it
    seconds: float = 0.0
    image: np.ndarray | None = None             # the pixels, with gather=True


class SceneCache:
    """Prepared scenes of one process, keyed by content, least recently used dropped first.

    Thread-safe: a worker with several threads builds a scene once while the others wait.
    ``builds`` counts preparations per key (for tests and for the batch's report).
    """

    def __init__(self, capacity: int = config.BATCH_SCENE_CACHE_SIZE):
        self.capacity = capacity
        self._items: OrderedDict[str, Prepared] = OrderedDict()
        self._lock = threading.Lock()
        self._building: dict[str, threading.Lock] = {}
        self.builds: dict[str, int] = {}

    def get(self, scene: Scene) -> Prepared:
        key = scene_key(scene)
        with self._lock:
            if key in self._items:
                self._items.move_to_end(key)
                return self._items[key]
            building = self._building.setdefault(key, threading.Lock())
        with building:
            with self._lock:
                if key in self._items:
                    return self._items[key]
            prepared = prepare(scene)
            with self._lock:
                self._items[key] = prepared
                self.builds[key] = self.builds.get(key, 0) + 1
                while len(self._items) > self.capacity:
                    self._items.popitem(last=False)
                self._building.pop(key, None)
            return prepared

    def clear(self):
        with self._lock:
            self._items.clear()
            self.builds.clear()


def scene_key(scene: Scene) -> str:
    """What a prepared scene depends on: the scene's objects, materials and lights (prepare()
    reads nothing else of it: camera and image settings change per frame), and for each mesh
    the path, size and modification time of its file and of the files beside it with the same
    name (an OBJ's .mtl): a stat, not a read, as meshes can be large."""
    h = sha256(repr((scene.objects, sorted(scene.materials.items()), scene.lights)).encode())
    for obj in scene.objects:
        if obj.shape == "mesh":
            mesh = Path(obj.mesh)
            from ..geometry import mesh_inputs

            try:
                # the files it names (MTL, textures) and those beside it with its name
                files = sorted({*mesh_inputs(mesh),
                                *mesh.parent.glob(f"{_glob_escape(mesh.stem)}.*")})
            except OSError:
                files = [mesh]
            for f in files:
                try:
                    st = f.stat()
                    h.update(f"{f}:{st.st_size}:{st.st_mtime_ns};".encode())
                except OSError:
                    h.update(f"{f}:missing;".encode())   # prepare() reports a missing mesh
    return h.hexdigest()


def _glob_escape(name: str) -> str:
    return "".join(f"[{c}]" if c in "*?[" else c for c in name)


_CACHE = SceneCache()           # one per process: per Dask worker, or the client in-process


_MARKERS_SEEN: set[str] = set()


def render_frame_task(task: FrameTask) -> FrameResult:
    """Run one frame task (on a Dask worker, or in-process). A bad scene comes back as the
    result's ``error``; anything else raises."""
    t0 = time.perf_counter()
    _undo_malloc_trim()
    worker = f"{socket.gethostname()}:{os.getpid()}"
    result = FrameResult(task.job, task.frame, task.path, worker=worker)
    try:
        if not task.gather:
            started = _check_marker(task)
            if _written_since(task.path, started):
                result.kept = True
                return result
        scene = task.scene
        prepared = _CACHE.get(scene).for_scene(scene)
        if task.turntable is not None:
            _, image = render_frame(prepared, task.frame, task.turntable, task.options)
        else:
            image = render(scene, options=task.options, prepared=prepared)
        if task.gather:
            result.image = image
        else:
            task.output.write(task.path, image)
    except InputError as exc:
        result.error = str(exc)
    result.seconds = time.perf_counter() - t0
    return result


_MALLOC_TUNED = False


def _undo_malloc_trim() -> None:
    """Once per process: if Dask's nanny set MALLOC_TRIM_THRESHOLD_ (it does for every worker
    it starts, e.g. under `dask worker`), give glibc back the thresholds its dynamic tuning
    reaches, so a render's large temporary arrays are reused instead of mapped afresh each
    time (see _fast_malloc_on_workers for what it costs)."""
    global _MALLOC_TUNED
    if _MALLOC_TUNED:
        return
    _MALLOC_TUNED = True
    if "MALLOC_TRIM_THRESHOLD_" not in os.environ or not sys.platform.startswith("linux"):
        return
    try:
        import ctypes

        libc = ctypes.CDLL("libc.so.6")
        libc.mallopt(-3, config.BATCH_WORKER_MMAP_THRESHOLD)   # M_MMAP_THRESHOLD
        libc.mallopt(-1, config.BATCH_WORKER_TRIM_THRESHOLD)   # M_TRIM_THRESHOLD
    except (OSError, AttributeError):
        pass   # not glibc: nothing to undo


def _check_marker(task: FrameTask) -> int:
    """The run marker's mtime (ns), after checking this worker sees the client's output folder."""
    path = Path(task.marker)
    try:
        st = path.stat()
        if task.marker not in _MARKERS_SEEN:
            if json.loads(path.read_text(encoding="utf-8")).get("token") != task.token:
                raise ValueError("another run's marker")
            _MARKERS_SEEN.add(task.marker)
    except (OSError, ValueError):
        raise ClusterError(f"the output folder is not visible on worker {socket.gethostname()}: "
                           "put it "
                         "on storage shared with the workers, or pass --gather",
                           str(path.parent)) from None
    return st.st_mtime_ns


def _written_since(path: str, started_ns: int) -> bool:
    try:
        return os.stat(path).st_mtime_ns >= started_ns
    except OSError:
        return False
