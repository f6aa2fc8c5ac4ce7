"""Batches: a list of scenes, each rendered once or as a turntable, split by frame, run
in-process or on a Dask cluster (``dask.distributed``).

    jobs:
      - scene: a.yaml                        # one image: out/000-a/image.png
      - {scene: b.yaml, turntable: {frames: 36}}   # out/001-b/frame_000.png ... frame_035.png
      - {scene: c.yaml, turntable: true, image: {width: 320}, format: exr}

Paths are relative to the job file. The client reads and validates every scene; the unit of
work is one frame (a plain render is a job of one frame), and a frame task carries its scene
(the parsed description, a few kB). A worker takes the prepared scene (meshes, normals, Embree
scene) from a cache local to its process, keyed by the scene's content: its objects, materials
and lights, and each mesh file's path, size and mtime (and those of files beside it with the
same name, e.g. an OBJ's .mtl). So a worker builds a scene once for all the frames of it that it
gets, and again only if something it depends on changed.

Frames are written by the workers themselves, atomically (temporary name, then rename), to the
output folder, which must therefore be on storage the workers share with the client; with
``gather=True`` the workers send the pixels back and the client writes them (for workers that
cannot see the output folder; it costs a transfer of 12 bytes per pixel). A worker that dies
mid-batch loses nothing: Dask re-runs its tasks elsewhere; a re-run finds a frame that the dead
worker completed in this run and keeps it instead of rendering it again, and a frame it was
writing was never renamed, so no frame is truncated or written twice. A bad scene fails its job
with the one-line error; the other jobs go on. Without a cluster the same tasks run here, one
after another, without importing Dask.
"""

from __future__ import annotations

import json
import os
import secrets
import socket
import sys
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass, field, replace
from hashlib import sha256
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np

from . import config
from .errors import SceneError
from .image_io import write_image
from .render import Prepared, RenderOptions, prepare, render
from .scene import Scene, _kind, _Reader, load_scene

FORMATS = ("png", "exr")
RESULT = "batch.json"          # the batch result, in the output folder
RUN_MARKER = ".raytrace-batch"  # written by the client at the start of a run (see _RunMarker)
IMAGE_KEYS = ("width", "height", "samples")
TURNTABLE_KEYS = ("frames", "degrees", "start_angle", "light_follows", "fps", "video")


# --------------------------------------------------------------------------------------------
# The job file
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Job:
    """One entry of a job file: a scene rendered once (``turntable`` None) or as a turntable
    (``turntable`` holds overrides of the scene's own ``turntable:`` section)."""

    index: int
    scene: str                                  # absolute path of the scene file
    turntable: Mapping[str, Any] | None = None
    image: Mapping[str, int] = field(default_factory=dict)   # overrides of image.width/height/samples
    format: str | None = None                   # None: the batch's default
    key: str = ""                               # "jobs[3]", for error messages

    @property
    def name(self) -> str:
        return Path(self.scene).stem


def load_jobs(path: str | Path) -> list[Job]:
    """Read and validate a job file. Raises SceneError naming the file and the key path."""
    from .scene import read_yaml

    path = Path(path)
    data = read_yaml(path)
    return jobs_from_dict(data, file=str(path), base_dir=path.parent)


def jobs_from_dict(data, file: str = "<jobs>", base_dir: str | Path = ".") -> list[Job]:
    """Validate a parsed job file. The scenes themselves are read later, job by job, so a bad
    scene fails only its own job; a bad job *file* fails before anything runs."""
    r = _Reader(file)
    base_dir = Path(base_dir)
    if not isinstance(data, dict):
        r.fail("", "expected a mapping with a 'jobs' list")
    top = r.mapping(data, "", ("jobs",))
    raw = top.get("jobs")
    if raw is None:
        r.fail("jobs", "missing")
    if not isinstance(raw, list) or not raw:
        r.fail("jobs", f"expected a non-empty list, got {_kind(raw)}")
    return [_job(r, item, i, base_dir) for i, item in enumerate(raw)]


def _job(r: _Reader, item, index: int, base_dir: Path) -> Job:
    key = f"jobs[{index}]"
    if isinstance(item, str):   # "- a.yaml" is short for "- {scene: a.yaml}"
        item = {"scene": item}
    d = r.mapping(item, key, ("scene", "turntable", "image", "format"))
    if "scene" not in d:
        r.fail(f"{key}.scene", "missing")
    rel = r.text(d["scene"], f"{key}.scene")
    scene = str((base_dir / rel).resolve())
    turntable = None
    tt = d.get("turntable", False)
    if tt is True or tt is None:
        turntable = {}
    elif isinstance(tt, dict):
        t = r.mapping(tt, f"{key}.turntable", TURNTABLE_KEYS)
        turntable = {}
        for k in ("degrees", "start_angle"):
            if k in t:
                turntable[k] = r.number(t[k], f"{key}.turntable.{k}")
        if "frames" in t:
            turntable["frames"] = r.number(t["frames"], f"{key}.turntable.frames", positive=True, integer=True)
        if turntable.get("degrees") == 0.0:
            r.fail(f"{key}.turntable.degrees", "must not be zero")
        if "light_follows" in t:
            turntable["light_follows"] = r.boolean(t["light_follows"], f"{key}.turntable.light_follows")
        if "fps" in t:
            turntable["fps"] = r.number(t["fps"], f"{key}.turntable.fps", positive=True)
        if "video" in t:
            from .turntable import VIDEO_FILES

            turntable["video"] = r.choice(t["video"], f"{key}.turntable.video", tuple(VIDEO_FILES))
    elif tt is not False:
        r.fail(f"{key}.turntable", f"expected true, false or a mapping, got {_kind(tt)}")
    img = r.mapping(d.get("image"), f"{key}.image", IMAGE_KEYS)
    image = {k: r.number(v, f"{key}.image.{k}", positive=True, integer=True) for k, v in img.items()}
    fmt = None
    if "format" in d:
        fmt = r.choice(d["format"], f"{key}.format", FORMATS)
    return Job(index, scene, turntable, image, fmt, key)


def job_folder(job: Job, n_jobs: int) -> str:
    """``003-bunny``: the job's index, zero-padded (3 digits, or more for big batches), and the
    scene file's name."""
    digits = max(3, len(str(n_jobs - 1)))
    return f"{job.index:0{digits}d}-{job.name}"


# --------------------------------------------------------------------------------------------
# Frame tasks: what a worker runs
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class FrameTask:
    """Render frame ``frame`` of job ``job`` and write it to ``path`` (or return it)."""

    job: int
    frame: int                                  # turntable frame index; 0 for a single render
    scene: Scene                                # validated by the client, overrides applied
    turntable: Any                              # turntable.TurntableSettings, or None
    options: RenderOptions
    path: str                                   # the output file
    float32: bool = False
    bit_depth: int = config.DEFAULT_PNG_BIT_DEPTH
    gather: bool = False                        # return the pixels instead of writing them
    exposure: float = 0.0                       # stops, applied when writing (image_io)
    display: str = config.DEFAULT_DISPLAY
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
            from .geometry import mesh_inputs

            try:
                # the files it names (MTL, textures) and those beside it with its name
                files = sorted({*mesh_inputs(mesh), *mesh.parent.glob(f"{_glob_escape(mesh.stem)}.*")})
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
        prepared = replace(_CACHE.get(scene), scene=scene)
        if task.turntable is not None:
            from .turntable import render_frame

            _, image = render_frame(prepared, task.frame, task.turntable, task.options)
        else:
            image = render(scene, options=task.options, prepared=prepared)
        if task.gather:
            result.image = image
        else:
            write_image(task.path, image, **_write_kwargs(task))
    except SceneError as exc:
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


def _write_kwargs(task: FrameTask) -> dict:
    return {"float32": task.float32, "bit_depth": task.bit_depth, "exposure": task.exposure,
            "display": task.display}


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
        raise SceneError(f"the output folder is not visible on worker {socket.gethostname()}: put it "
                         "on storage shared with the workers, or pass --gather", str(path.parent)) from None
    return st.st_mtime_ns


def _written_since(path: str, started_ns: int) -> bool:
    try:
        return os.stat(path).st_mtime_ns >= started_ns
    except OSError:
        return False


# --------------------------------------------------------------------------------------------
# The client: plan the frames, run them, collect the result
# --------------------------------------------------------------------------------------------

@dataclass
class JobResult:
    index: int
    scene: str
    folder: str
    frames: list[str] = field(default_factory=list)    # every frame written, in frame order
    angles: list[float] | None = None                  # turntable jobs
    error: str | None = None
    expected: int = 0
    fps: float | None = None                           # turntable jobs: of the GIF and video
    video: str | None = None                           # turntable jobs: "mp4", "webm" or None

    @property
    def ok(self) -> bool:
        return self.error is None and len(self.frames) == self.expected


@dataclass
class BatchResult:
    jobs: list[JobResult]
    seconds: float = 0.0
    kept: int = 0           # frames a re-run task found complete (their worker had died)
    builds: int = 0         # scene preparations (in-process only; workers count their own)

    @property
    def frames(self) -> int:
        return sum(len(j.frames) for j in self.jobs)

    @property
    def failed(self) -> list[JobResult]:
        return [j for j in self.jobs if not j.ok]

    def to_dict(self) -> dict:
        return {"seconds": round(self.seconds, 3), "frames": self.frames,
                "jobs": [{"index": j.index, "scene": j.scene, "folder": j.folder,
                          "status": "done" if j.ok else "failed", "error": j.error,
                          "frames": j.frames, **({"angles": j.angles} if j.angles is not None else {})}
                         for j in self.jobs]}


def plan(jobs: list[Job], out_dir: str | Path, *, fmt: str = "png",
         image: Mapping[str, int] | None = None, options: RenderOptions | None = None,
         float32: bool = False, bit_depth: int = config.DEFAULT_PNG_BIT_DEPTH,
         gather: bool = False, exposure: float = 0.0,
         display: str = config.DEFAULT_DISPLAY,
         video: str | None = None) -> tuple[list[JobResult], list[FrameTask]]:
    """Each job's result (failed already if its scene does not load) and its frame tasks.

    ``image`` overrides apply to every job, after the job's own (the command line's flags);
    ``video`` is the video of turntable jobs that name none.
    """
    options = options or RenderOptions()
    out = Path(out_dir)
    results, tasks = [], []
    for job in jobs:
        folder = out / job_folder(job, len(jobs))
        res = JobResult(job.index, job.scene, str(folder))
        results.append(res)
        overrides = {**job.image, **(image or {})}
        if image and ("width" in image or "height" in image):
            # the command line's size replaces the job's (one flag alone: the scene's aspect)
            overrides = {k: v for k, v in overrides.items() if k not in IMAGE_KEYS[:2] or k in image}
        try:
            scene = load_scene(job.scene)
            if overrides:
                # --width or --height alone keeps the scene's aspect ratio
                rest = dict(overrides)
                scene = scene.with_size(rest.pop("width", None), rest.pop("height", None))
                scene = scene.with_image(**rest) if rest else scene
            ext = job.format or fmt
            if job.turntable is None:
                settings, paths = None, [folder / f"image.{ext}"]
            else:
                from .turntable import frame_name, settings_from_scene

                tt = dict(job.turntable)
                res.video = tt.pop("video", None) or video
                settings = settings_from_scene(scene, **tt)
                res.angles, res.fps = settings.angles(), settings.fps
                paths = [folder / frame_name(i, settings.frames, ext) for i in range(settings.frames)]
        except SceneError as exc:
            res.error = str(exc)
            continue
        res.expected = len(paths)
        tasks += [FrameTask(job.index, i, scene, settings, options, str(p), float32, bit_depth, gather,
                            exposure, display) for i, p in enumerate(paths)]
    return results, tasks


class _RunMarker:
    """A file the client writes in the output folder when a run starts. Workers check they
    can read it (so the folder really is shared) and compare a frame's mtime with its: a frame
    already there and newer was completed in this run by a worker that then died."""

    def __init__(self, out: Path):
        self.path = out / RUN_MARKER
        self.token = secrets.token_hex(8)

    def __enter__(self):
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.path.write_text(json.dumps({"token": self.token, "pid": os.getpid(),
                                         "host": socket.gethostname()}) + "\n", encoding="utf-8")
        return self

    def __exit__(self, *exc):
        try:
            self.path.unlink()
        except OSError:
            pass


def run_batch(jobs: list[Job], out_dir: str | Path, *, client=None, fmt: str = "png",
              image: Mapping[str, int] | None = None, options: RenderOptions | None = None,
              float32: bool = False, bit_depth: int = config.DEFAULT_PNG_BIT_DEPTH,
              gather: bool = False, progress: bool = False, exposure: float = 0.0,
              display: str = config.DEFAULT_DISPLAY, video: str | None = None) -> BatchResult:
    """Render every frame of every job into ``out_dir``; return what was written.

    ``client``: a ``distributed.Client`` to run on its cluster, or None to run here. A job
    whose scene is bad fails with its one-line error (``JobResult.error``) and its remaining
    frames are cancelled; the other jobs complete. ``out_dir/batch.json`` records the result.
    On a cluster, ``options.threads`` None means BATCH_WORKER_RENDER_THREADS per frame.
    A turntable job whose frames are all written gets its contact sheet and GIF (and video:
    the job's ``turntable.video``, else ``video``) like ``raytrace turntable``, made here.
    """
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise SceneError("output must be a folder", str(out))
    results, tasks = plan(jobs, out, fmt=fmt, image=image, options=_cluster_options(options, client),
                          float32=float32, bit_depth=bit_depth, gather=gather and client is not None,
                          exposure=exposure, display=display, video=video)
    t0 = time.perf_counter()
    batch = BatchResult(results)
    by_job = {r.index: r for r in results}
    done: dict[int, dict[int, str]] = {r.index: {} for r in results}
    builds_before = sum(_CACHE.builds.values())

    def collect(result: FrameResult) -> bool:
        job = by_job[result.job]
        if result.error is not None:
            job.error = job.error or result.error
            return False
        done[result.job][result.frame] = result.path
        batch.kept += result.kept
        return True

    bar = _progress(len(tasks), progress)
    try:
        execute(tasks, out, collect, client, bar)
    finally:
        bar.close()
    for r in results:
        r.frames = [done[r.index][i] for i in sorted(done[r.index])]
        if r.error is None and len(r.frames) != r.expected:
            r.error = f"{r.expected - len(r.frames)} of {r.expected} frames missing"
        if r.ok and r.angles is not None:
            from .turntable import write_previews

            try:
                write_previews(Path(r.folder), [Path(f).name for f in r.frames], r.fps, video=r.video)
            except SceneError as exc:
                r.error = str(exc)
    batch.seconds = time.perf_counter() - t0
    if client is None:
        batch.builds = sum(_CACHE.builds.values()) - builds_before
    out.mkdir(parents=True, exist_ok=True)
    _write_json_atomic(out / RESULT, batch.to_dict())
    return batch


def render_frames_on_cluster(client, scene: Scene, settings, paths: Mapping[int, str | Path], *,
                             options: RenderOptions | None = None, float32: bool = False,
                             bit_depth: int = config.DEFAULT_PNG_BIT_DEPTH, exposure: float = 0.0,
                             display: str = config.DEFAULT_DISPLAY, gather: bool = False,
                             done: list[int] | None = None, bar=None) -> list[int]:
    """Render turntable frames ``paths`` (index -> output file) of ``scene`` on the cluster of
    ``client``, written as ``run_batch`` writes them; return the indices done, in the order
    they completed (also appended to ``done`` as they do). Raises the frames' SceneError."""
    done = [] if done is None else done
    if not paths:
        return done
    out = Path(next(iter(paths.values()))).parent
    options = _cluster_options(options, client)
    tasks = [FrameTask(0, i, scene, settings, options, str(p), float32, bit_depth, gather, exposure, display)
             for i, p in paths.items()]
    errors: list[str] = []

    def collect(result: FrameResult) -> bool:
        if result.error is not None:
            errors.append(result.error)
            return False
        done.append(result.frame)
        return True

    execute(tasks, out, collect, client, bar or _NoBar())
    if errors:
        raise SceneError(errors[0])
    return done


def _cluster_options(options: RenderOptions | None, client) -> RenderOptions:
    options = options or RenderOptions()
    if client is not None and options.threads is None:
        options = replace(options, threads=config.BATCH_WORKER_RENDER_THREADS)
    return options


def execute(tasks: list[FrameTask], out: Path, collect: Callable[[FrameResult], bool], client=None,
            bar=None) -> None:
    """Run frame tasks here (``client`` None) or on the cluster, passing each result to
    ``collect`` as it completes (writing gathered pixels first); when ``collect`` returns
    False the job's remaining frames are cancelled. Cleans up after workers that died."""
    bar = bar or _NoBar()

    def finish(result: FrameResult) -> bool:
        bar.update(1)
        if result.error is None and result.image is not None:   # gathered: the client writes it
            write_image(result.path, result.image, **_write_kwargs(result_task[result.job, result.frame]))
            result.image = None
        return collect(result)

    result_task = {(t.job, t.frame): t for t in tasks}
    with _RunMarker(out) as marker:
        tasks = [replace(t, marker=str(marker.path), token=marker.token) for t in tasks]
        (_run_here if client is None else _run_on_cluster)(tasks, finish, client)
    _remove_orphan_temps(tasks)


def _remove_orphan_temps(tasks: list[FrameTask]) -> None:
    """Delete the temporary files of this batch's frames that a worker which died while writing
    left behind (image_io names them ``.<stem>.<random>.tmp<suffix>`` beside the frame)."""
    frames: dict[Path, set[tuple[str, str]]] = {}
    for t in tasks:
        p = Path(t.path)
        frames.setdefault(p.parent, set()).add((p.stem, p.suffix))
    for folder, names in frames.items():
        if not folder.is_dir():
            continue
        for tmp in folder.glob(".*.tmp.*"):
            stem, _, rest = tmp.name[1:].partition(".")
            suffix = tmp.name[tmp.name.rfind(".tmp.") + 4:]
            if (stem, suffix) in names and ".tmp." in rest:
                try:
                    tmp.unlink()
                except OSError:
                    pass


def _run_here(tasks: list[FrameTask], collect: Callable[[FrameResult], bool], client=None):
    failed: set[int] = set()
    for task in tasks:
        if task.job in failed:
            continue
        if not collect(render_frame_task(task)):
            failed.add(task.job)


def _run_on_cluster(tasks: list[FrameTask], collect: Callable[[FrameResult], bool], client):
    from distributed import as_completed

    run = secrets.token_hex(4)
    futures = client.map(render_frame_task, tasks, pure=False,
                         key=[f"raytrace-frame-{t.job}-{t.frame}-{run}" for t in tasks])
    by_job: dict[int, list] = {}
    for f, t in zip(futures, tasks):
        by_job.setdefault(t.job, []).append(f)
    task_of = {f.key: t for f, t in zip(futures, tasks)}
    failed: set[int] = set()
    try:
        for future in as_completed(futures):
            task = task_of[future.key]
            if task.job in failed or future.cancelled():
                continue
            if future.status == "error":
                exc = future.exception()
                msg = f"{type(exc).__name__}: {exc}".splitlines()[0]
                result = FrameResult(task.job, task.frame, task.path, error=msg)
            else:
                result = future.result()
            if not collect(result):
                failed.add(task.job)
                client.cancel([f for f in by_job[task.job] if not f.done()])
    except BaseException:
        client.cancel(futures)
        raise


def _progress(total: int, enabled: bool):
    """A tqdm bar on stderr (frames done, rate, ETA), or a silent stand-in."""
    if not enabled:
        return _NoBar()
    from tqdm import tqdm

    return tqdm(total=total, unit="frame", desc="batch", file=sys.stderr, dynamic_ncols=True,
                smoothing=0.1)


class _NoBar:
    def update(self, n=1):
        pass

    def close(self):
        pass


def _write_json_atomic(path: Path, data) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp")
    try:
        tmp.write_text(json.dumps(data, indent=1) + "\n", encoding="utf-8")
        os.replace(tmp, path)
    except BaseException:
        try:
            tmp.unlink()
        except FileNotFoundError:
            pass
        raise


# --------------------------------------------------------------------------------------------
# Clusters
# --------------------------------------------------------------------------------------------

def connect(scheduler: str | None = None, workers: int | None = None):
    """A context manager giving a ``distributed.Client``: to the scheduler at ``scheduler``
    (``tcp://host:8786``), or to a new local cluster of ``workers`` processes with one thread
    each on the loopback interface; or None (in-process) when neither is given."""
    import contextlib

    if scheduler is None and workers is None:
        return contextlib.nullcontext(None)
    if scheduler is not None and workers is not None:
        raise SceneError("give either --scheduler or --workers, not both")
    if workers is not None and workers <= 0:
        raise SceneError("--workers must be positive")
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise SceneError("running on a Dask cluster needs dask.distributed: "
                         "pip install 'raytrace[distributed]'") from None
    stack = contextlib.ExitStack()
    try:
        if scheduler is not None:
            try:
                client = Client(scheduler, timeout=config.BATCH_CONNECT_TIMEOUT_SECONDS)
            except (OSError, TimeoutError, ValueError) as exc:
                raise SceneError(f"cannot reach the Dask scheduler: {str(exc).splitlines()[0]}",
                                 scheduler) from None
            stack.enter_context(client)
        else:
            stack.enter_context(_fast_malloc_on_workers())
            cluster = stack.enter_context(LocalCluster(
                n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                dashboard_address=None))
            client = stack.enter_context(Client(cluster))
    except BaseException:
        stack.close()
        raise

    @contextlib.contextmanager
    def managed():
        with stack:
            yield client
    return managed()


def _fast_malloc_on_workers():
    """Dask's nanny starts workers with MALLOC_TRIM_THRESHOLD_=65536, which stops glibc from
    raising its mmap threshold: every large temporary array of a render is then mapped and
    unmapped afresh, and a frame took 1.6-1.8x as long (tools/bench_batch.py; 0.92-1.05 s
    against 0.58 s, the teapot at 640x480 on one thread). Workers of our LocalCluster keep the
    other settings and glibc's default."""
    import dask

    environ = dict(dask.config.get("distributed.nanny.pre-spawn-environ", {}))
    environ.pop("MALLOC_TRIM_THRESHOLD_", None)
    return dask.config.set({"distributed.nanny.pre-spawn-environ": environ})


def add_cluster_flags(p) -> None:
    """``--scheduler`` and ``--workers``, for every sub-command that can run on Dask."""
    g = p.add_mutually_exclusive_group()
    g.add_argument("--scheduler", metavar="ADDRESS",
                   help="run on the Dask cluster whose scheduler is at ADDRESS (tcp://host:8786)")
    g.add_argument("--workers", type=int, metavar="N",
                   help="start a local Dask cluster of N worker processes (one thread each)")
    p.add_argument("--gather", action="store_true",
                   help="with a cluster: send the pixels back and write them here, for workers "
                        "that do not share the output folder")


# --------------------------------------------------------------------------------------------
# The ``raytrace batch`` sub-command
# --------------------------------------------------------------------------------------------

def add_command(subparsers) -> None:
    from .cli import add_image_flags, add_output_flags

    p = subparsers.add_parser("batch", help="render a list of scenes and turntables, "
                              "in-process or on a Dask cluster")
    p.add_argument("jobs", help="the YAML job file (jobs: [{scene: a.yaml}, ...])")
    p.add_argument("-o", "--output", required=True, help="output folder (one sub-folder per job)")
    p.add_argument("--format", choices=FORMATS, default="png",
                   help="image files of jobs without their own format: png (sRGB) or exr (linear)")
    p.add_argument("--quiet", action="store_true", help="no progress bar and no summary")
    p.add_argument("--video", choices=("mp4", "webm"),
                   help="turntable jobs also write turntable.mp4 (H.264) or .webm (VP9) (a job's "
                        "turntable.video overrides it)")
    add_cluster_flags(p)
    add_image_flags(p)
    add_output_flags(p)
    p.set_defaults(func=cmd_batch)


def cmd_batch(args) -> int:
    from .cli import output_settings, render_options

    jobs = load_jobs(args.jobs)
    image = {}
    for flag in IMAGE_KEYS:
        value = getattr(args, flag)
        if value is not None:
            if value <= 0:
                raise SceneError(f"--{flag} must be positive", args.jobs)
            image[flag] = value
    for flag in ("adaptive", "alpha"):
        if getattr(args, flag, False):
            image[flag] = True
    if getattr(args, "aov", None):
        raise SceneError("--aov is not supported by batches yet (render the scene on its own)", args.jobs)
    written = output_settings(args)
    if args.video:
        from .turntable import check_video

        check_video(args.video)
    if args.threads is not None and args.threads <= 0:
        raise SceneError("--threads must be positive", args.jobs)
    options = render_options(args)   # threads None: every core here, one per frame on a cluster
    progress = not args.quiet and sys.stderr.isatty()
    with connect(args.scheduler, args.workers) as client:
        result = run_batch(jobs, args.output, client=client, fmt=args.format, image=image,
                           options=options, gather=args.gather, progress=progress, video=args.video,
                           **written)
    for job in result.failed:
        print(f"raytrace: error: {jobs[job.index].key} failed: {job.error}", file=sys.stderr)
    if not args.quiet:
        n_ok = len(result.jobs) - len(result.failed)
        rate = result.frames / result.seconds if result.seconds > 0 else 0.0
        print(f"batch: {n_ok} of {len(result.jobs)} jobs done, {result.frames} frames in "
              f"{args.output} in {result.seconds:.2f} s ({rate:.2f} frames/s)")
    return 1 if result.failed else 0
