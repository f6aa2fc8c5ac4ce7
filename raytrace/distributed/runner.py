"""Batches: a list of scenes, each rendered once or as a turntable, split by frame, run
in-process or on a Dask cluster (``dask.distributed``).

The job file is jobs.py's; the frame tasks a worker runs and its cache of prepared scenes are
tasks.py's; connecting to a cluster is cluster.py's. The client reads and validates every scene.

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
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable, Mapping

from .. import config
from ..errors import InputError
from ..framing import load_scene
from ..io.atomic import write_text
from ..io.images import OutputSettings
from ..io.progress import progress_bar
from ..pipeline.options import RenderOptions
from ..scene.model import Scene
from ..turntables.folder import frame_name, write_previews
from ..turntables.orbit import TurntableSettings, settings_from_scene
from .jobs import IMAGE_KEYS, Job, job_folder
from .tasks import _CACHE, FrameResult, FrameTask, render_frame_task

RESULT = "batch.json"          # the batch result, in the output folder
RUN_MARKER = ".raytrace-batch"  # written by the client at the start of a run (see _RunMarker)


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
                          "frames": j.frames,
                          **({"angles": j.angles} if j.angles is not None else {})}
                         for j in self.jobs]}


def plan(jobs: list[Job], out_dir: str | Path, *, fmt: str = "png",
         image: Mapping[str, int] | None = None, options: RenderOptions | None = None,
         output: OutputSettings = OutputSettings(), gather: bool = False,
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
            overrides = {k: v for k, v in overrides.items() if k not in IMAGE_KEYS[:2] or k
                         in image}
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
                tt = dict(job.turntable)
                res.video = tt.pop("video", None) or video
                settings = settings_from_scene(scene, **tt)
                res.angles, res.fps = settings.angles(), settings.fps
                paths = [folder / frame_name(i, settings.frames, ext)
                         for i in range(settings.frames)]
        except InputError as exc:
            res.error = str(exc)
            continue
        res.expected = len(paths)
        tasks += [FrameTask(job.index, i, scene, settings, options, str(p), output, gather)
                  for i, p in enumerate(paths)]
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
              output: OutputSettings = OutputSettings(), gather: bool = False,
              progress: bool = False, video: str | None = None) -> BatchResult:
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
        raise InputError("output must be a folder", str(out))
    results, tasks = plan(jobs, out, fmt=fmt, image=image,
                          options=_cluster_options(options, client),
                          output=output, gather=gather and client is not None, video=video)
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

    bar = progress_bar(len(tasks), "batch", progress)
    try:
        execute(tasks, out, collect, client, bar)
    finally:
        bar.close()
    for r in results:
        r.frames = [done[r.index][i] for i in sorted(done[r.index])]
        if r.error is None and len(r.frames) != r.expected:
            r.error = f"{r.expected - len(r.frames)} of {r.expected} frames missing"
        if r.ok and r.angles is not None:
            try:
                write_previews(Path(r.folder), [Path(f).name for f in r.frames], r.fps,
                               video=r.video)
            except InputError as exc:
                r.error = str(exc)
    batch.seconds = time.perf_counter() - t0
    if client is None:
        batch.builds = sum(_CACHE.builds.values()) - builds_before
    out.mkdir(parents=True, exist_ok=True)
    write_text(out / RESULT, json.dumps(batch.to_dict(), indent=1) + "\n")
    return batch


def render_frames_on_cluster(client, scene: Scene, settings: TurntableSettings,
                             paths: Mapping[int, str | Path], *,
                             options: RenderOptions | None = None,
                             output: OutputSettings = OutputSettings(), gather: bool = False,
                             done: list[int] | None = None, bar=None) -> list[int]:
    """Render turntable frames ``paths`` (index -> output file) of ``scene`` on the cluster of
    ``client``, written as ``run_batch`` writes them; return the indices done, in the order
    they completed (also appended to ``done`` as they do). Raises the frames' InputError."""
    done = [] if done is None else done
    if not paths:
        return done
    out = Path(next(iter(paths.values()))).parent
    options = _cluster_options(options, client)
    tasks = [FrameTask(0, i, scene, settings, options, str(p), output, gather)
             for i, p in paths.items()]
    errors: list[str] = []

    def collect(result: FrameResult) -> bool:
        if result.error is not None:
            errors.append(result.error)
            return False
        done.append(result.frame)
        return True

    execute(tasks, out, collect, client, bar)
    if errors:
        raise InputError(errors[0])
    return done


def cluster_frames(client, scene: Scene, settings: TurntableSettings, *,
                   options: RenderOptions | None = None, output: OutputSettings = OutputSettings(),
                   gather: bool = False):
    """A turntable frame runner (turntables.folder.FrameRunner) on the cluster of ``client``:
    each worker prepares the scene itself; the previews are read back from the frames."""

    def run_frames(todo, paths, done, bar) -> dict:
        render_frames_on_cluster(client, scene, settings, paths, options=options, output=output,
                                 gather=gather, done=done, bar=bar)
        return {}

    return run_frames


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
    bar = bar or progress_bar(len(tasks), "", False)

    def finish(result: FrameResult) -> bool:
        bar.update(1)
        if result.error is None and result.image is not None:   # gathered: the client writes it
            result_task[result.job, result.frame].output.write(result.path, result.image)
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
    for f, t in zip(futures, tasks, strict=True):
        by_job.setdefault(t.job, []).append(f)
    task_of = {f.key: t for f, t in zip(futures, tasks, strict=True)}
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
