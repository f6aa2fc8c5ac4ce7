"""A turntable's folder: frames, a contact sheet, a GIF (and a video), and a manifest, written
resumably. The frames are rendered by a frame runner (here, in this process, by default; on a
Dask cluster, distributed/runner.py's): this module knows no Dask."""

from __future__ import annotations

import hashlib
import json
import re
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable, Mapping

import numpy as np

from ..errors import InputError
from ..io.atomic import write_text
from ..io.images import OutputSettings, read_image, write_image
from ..io.previews import VIDEO_FILES, check_video, contact_sheet, preview, write_gif, write_video
from ..io.progress import progress_bar
from ..pipeline.options import RenderOptions, RenderStats
from ..pipeline.prepare import Prepared
from ..scene.model import Scene
from .orbit import TurntableSettings, prepared_for, render_frame

FORMATS = ("png", "exr")
MANIFEST = "turntable.json"
SHEET = "sheet.png"
GIF = "turntable.gif"


def frame_name(index: int, frames: int, fmt: str) -> str:
    """``frame_007.png``: zero-padded to 3 digits, or more when ``frames`` needs them."""
    digits = max(3, len(str(frames - 1)))
    return f"frame_{index:0{digits}d}.{fmt}"


def manifest(scene: Scene, settings: TurntableSettings, fmt: str, options: RenderOptions,
             output: OutputSettings = OutputSettings()) -> dict:
    """What the frames in a folder were rendered from (JSON-ready); ``--resume`` refuses a
    folder whose manifest differs in any of it."""
    from ..geometry import scene_inputs

    info = {
        "scene": str(Path(scene.path).resolve()) if scene.path else "",
        # the scene file, meshes, MTL files and textures: a change to any voids the frames
        "inputs_sha256": {str(p): _sha256(p) for p in scene_inputs(scene)},
        "frames": settings.frames, "degrees": settings.degrees,
        "start_angle": settings.start_angle, "light_follows": settings.light_follows,
        **asdict(scene.image),            # width, height, samples, background, ...
        "format": fmt, "terminator_fix": options.terminator_fix,
        "float32": bool(output.float32 and fmt == "exr"),
        "bit_depth": output.bit_depth if fmt == "png" else None,
        "exposure": output.exposure, "display": output.display if fmt == "png" else None,
        "angles": settings.angles(),
    }
    return json.loads(json.dumps(info))   # tuples as lists, as read back from the file


def _sha256(path: Path) -> str:
    """SHA-256 of a file's bytes, read in blocks; "missing" for a file that is not there."""
    h = hashlib.sha256()
    try:
        with open(path, "rb") as f:
            while block := f.read(1 << 20):
                h.update(block)
    except OSError:
        return "missing"
    return h.hexdigest()


@dataclass
class TurntableRun:
    """What ``write_turntable`` did: frame indices rendered and skipped, and seconds spent."""

    rendered: list[int]
    skipped: list[int]
    setup_seconds: float
    render_seconds: float
    preview_seconds: float
    empty: list[int] = field(default_factory=list)   # frames rendered here whose rays hit nothing


# run_frames(todo, paths, done, bar): render the frames ``todo`` into ``paths[i]`` (atomically),
# append each index to ``done`` as its file is complete and advance ``bar``; return the previews
# (preview) it made, by index (the others are read back from the files).
FrameRunner = Callable[[list, Mapping[int, Path], list, object], dict]


class LocalFrames:
    """The frame runner of this process: one prepared scene, frame after frame; ``empty`` lists
    the frames whose rays hit nothing."""

    def __init__(self, prepared: Prepared, settings: TurntableSettings, options: RenderOptions,
                 output: OutputSettings):
        self.prepared, self.settings, self.options, self.output = (prepared, settings, options,
                                                                   output)
        self.empty: list[int] = []

    def __call__(self, todo, paths, done, bar) -> dict:
        previews = {}
        for i in todo:
            stats = RenderStats()
            _, image = render_frame(self.prepared, i, self.settings, self.options, stats=stats)
            if stats.rays["primary"] and not stats.work["hits"]:
                self.empty.append(i)
            self.output.write(paths[i], image)
            # previews show what the frames show (skipped frames are read back exposed)
            exposure = self.output.exposure
            previews[i] = preview(image * np.float32(2.0 ** exposure) if exposure else image)
            done.append(i)
            bar.update(1)
        return previews


def write_turntable(scene: Scene, out_dir: str | Path, settings: TurntableSettings, *,
                    fmt: str = "png", resume: bool = False, options: RenderOptions | None = None,
                    progress: bool = False, output: OutputSettings = OutputSettings(),
                    prepared: Prepared | None = None, run_frames: FrameRunner | None = None,
                    video: str | None = None) -> TurntableRun:
    """Render the turntable into ``out_dir``: ``frame_000.<fmt>`` ..., ``sheet.png``,
    ``turntable.gif``, with ``video`` (``mp4`` or ``webm``) ``turntable.<video>`` (write_video),
    and ``turntable.json`` (the settings, each frame's angle, the inputs' SHA-256).

    Every file is written atomically, so a present frame is a complete one: ``resume`` skips
    frames already there (after checking the manifest matches); without it, the folder's
    frames (of any earlier run, however many) and videos are removed first and all rendered
    again. On KeyboardInterrupt the frame being rendered is dropped and TurntableInterrupted
    propagates; the frames before it stay. ``run_frames`` (FrameRunner) renders the frames
    elsewhere, e.g. on a Dask cluster (distributed.runner.cluster_frames); by default they
    render here (LocalFrames), from ``prepared`` or a preparation made now.
    """
    if fmt not in FORMATS:
        raise InputError(f"unknown frame format '{fmt}' (expected {' or '.join(FORMATS)})", "",
                         "format")
    if video is not None:
        check_video(video)
    options = options or RenderOptions()
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise InputError("output must be a folder", str(out))
    out.mkdir(parents=True, exist_ok=True)
    info = manifest(scene, settings, fmt, options, output)
    manifest_path = out / MANIFEST
    if resume and manifest_path.is_file():
        _check_manifest(manifest_path, info)
    write_text(manifest_path, json.dumps(info, indent=1) + "\n")

    names = [frame_name(i, settings.frames, fmt) for i in range(settings.frames)]
    present = {i for i, n in enumerate(names) if (out / n).is_file()}
    if not resume:
        # Frames of an earlier run stay only if they belong to this one: a fresh run that is
        # interrupted must not leave old frames for a later --resume to take as its own, nor
        # frames past this run's last, or a video of the old frames.
        remove_outputs(out)
        present = set()
    skipped = sorted(present)
    todo = [i for i in range(settings.frames) if i not in present]

    t0 = time.perf_counter()
    local = None
    if run_frames is None:
        if todo:
            prepared = prepared_for(scene, prepared)
        run_frames = local = LocalFrames(prepared, settings, options, output)
    t1 = time.perf_counter()

    rendered: list[int] = []
    bar = progress_bar(settings.frames, "turntable", progress, done=len(skipped))
    try:
        previews = run_frames(todo, {i: out / names[i] for i in todo}, rendered,
                              bar) if todo else {}
    except KeyboardInterrupt:
        raise TurntableInterrupted(rendered, skipped, settings.frames) from None
    finally:
        bar.close()
    t2 = time.perf_counter()

    write_previews(out, names, settings.fps, previews, video)
    t3 = time.perf_counter()
    return TurntableRun(rendered, skipped, t1 - t0, t2 - t1, t3 - t2, local.empty if local else [])


FRAME_FILE = re.compile(r"frame_\d{3,}\.(png|exr)")


def remove_outputs(out: Path) -> None:
    """Remove the frames (``frame_<digits>.png|exr``, any count) and videos of ``out``."""
    for p in out.iterdir():
        if FRAME_FILE.fullmatch(p.name) or p.name in VIDEO_FILES.values():
            p.unlink()


def write_previews(out: Path, names: list[str], fps: float, previews: dict | None = None,
                   video: str | None = None) -> None:
    """The contact sheet and the GIF of the frames ``names`` in ``out`` (``previews`` holds
    those already made, by frame index; the others are read back), and with ``video`` the
    video of the frames (write_video)."""
    previews = dict(previews or {})
    for i, name in enumerate(names):
        if i not in previews:
            previews[i] = preview(read_image(out / name))
    ordered = [previews[i] for i in range(len(names))]
    write_image(out / SHEET, contact_sheet(ordered))
    write_gif(out / GIF, ordered, fps)
    if video is not None:
        write_video(out / VIDEO_FILES[video], [out / n for n in names], fps, video)


class TurntableInterrupted(KeyboardInterrupt):
    """Ctrl-C during ``write_turntable``: which frames are complete on disk."""

    def __init__(self, rendered: list[int], skipped: list[int], frames: int):
        super().__init__(f"{len(rendered) + len(skipped)} of {frames} frames complete")
        self.rendered, self.skipped, self.frames = rendered, skipped, frames


def _check_manifest(path: Path, expected: dict) -> None:
    try:
        found = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise InputError(f"cannot read the manifest of the frames to resume: {exc}",
                         str(path)) from None
    for key, value in expected.items():
        if key == "angles":
            continue  # follows from frames, degrees and start_angle, compared on their own
        if found.get(key) != value:
            if key == "inputs_sha256":
                before = found.get(key) if isinstance(found.get(key), dict) else {}
                changed = [f for f in sorted(set(value) | set(before)) if before.get(f)
                           != value.get(f)]
                what = "the scene file" if changed[0] == expected["scene"] else changed[0]
                raise InputError(f"--resume: {what} changed since these frames were rendered; "
                                 "use another output folder, or drop --resume", str(path), key)
            raise InputError(f"--resume: these frames were rendered with {key} = "
                             f"{found.get(key)!r}, not {value!r}; use another output folder, or "
                             "drop --resume",
                             str(path), key)
