"""Turntables: a ring of viewpoints around the scene, rendered from one prepared scene.

The camera orbits the scene's ``look_at`` point about the axis through it along the camera's
``up``, keeping its distance and elevation; the lights stay fixed in the world (so highlights
slide across the surface), or, with ``light_follows``, turn with the camera (a headlight).
Angles are degrees, right-handed about ``up``: a positive angle moves the camera to its right.
Frame ``i`` of ``frames`` is at ``start_angle + degrees * i / frames``, so a full turn does not
repeat frame 0 at the end.

    for angle, image in raytrace.turntable(scene, frames=36):
        ...

``render_frame(prepared, index, settings)`` renders one frame by index from a prepared scene
(the unit of work for batch schedulers); ``write_turntable`` writes frames, a contact sheet and
a GIF to a folder, resumably. Note: ``raytrace.turntable`` is the generator function; this
module is ``sys.modules["raytrace.turntable"]``.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import re
import sys
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Iterable, Iterator

import numpy as np
import OpenImageIO as oiio

from . import config
from .atomic import atomic_output, write_text
from .errors import SceneError
from .image_io import read_image, to_display, write_image
from .render import Prepared, RenderOptions, RenderStats, prepare, render
from .scene import Light, Scene, _Reader

log = logging.getLogger("raytrace")

SECTION = "turntable"
FORMATS = ("png", "exr")
MANIFEST = "turntable.json"
SHEET = "sheet.png"
GIF = "turntable.gif"


@dataclass(frozen=True)
class TurntableSettings:
    """A ring of ``frames`` views over ``degrees`` from ``start_angle`` (degrees); ``fps`` is
    the GIF preview's frame rate."""

    frames: int = config.DEFAULT_TURNTABLE_FRAMES
    degrees: float = config.DEFAULT_TURNTABLE_DEGREES
    start_angle: float = 0.0
    light_follows: bool = False
    fps: float = config.DEFAULT_TURNTABLE_FPS

    def angle(self, index: int) -> float:
        """Orbit angle in degrees of frame ``index`` (0-based)."""
        if not 0 <= index < self.frames:
            raise IndexError(f"frame {index} of a {self.frames}-frame turntable")
        return self.start_angle + self.degrees * index / self.frames

    def angles(self) -> list[float]:
        return [self.angle(i) for i in range(self.frames)]


def settings_from_scene(scene: Scene, **overrides) -> TurntableSettings:
    """The scene's ``turntable:`` section, validated, with ``overrides`` (those not None) on top.

    Errors name the scene file and the key path, e.g. ``turntable.frames: must be positive``.
    """
    r = _Reader(scene.path)
    d = r.mapping(scene.extra.get(SECTION), SECTION,
                  ("frames", "degrees", "start_angle", "light_follows", "fps"))
    kw = {}
    if "frames" in d:
        kw["frames"] = r.number(d["frames"], f"{SECTION}.frames", positive=True, integer=True)
    if "degrees" in d:
        kw["degrees"] = r.number(d["degrees"], f"{SECTION}.degrees")
        if kw["degrees"] == 0.0:
            r.fail(f"{SECTION}.degrees", "must not be zero")
    if "start_angle" in d:
        kw["start_angle"] = r.number(d["start_angle"], f"{SECTION}.start_angle")
    if "light_follows" in d:
        kw["light_follows"] = r.boolean(d["light_follows"], f"{SECTION}.light_follows")
    if "fps" in d:
        kw["fps"] = r.number(d["fps"], f"{SECTION}.fps", positive=True)
    settings = TurntableSettings(**kw)
    return check_overrides(settings, scene.path, **overrides)


def check_overrides(settings: TurntableSettings, file: str = "", **overrides) -> TurntableSettings:
    """``settings`` with the given values (those not None) replaced, validated like the YAML."""
    changes = {k: v for k, v in overrides.items() if v is not None}
    unknown = set(changes) - set(TurntableSettings.__dataclass_fields__)
    if unknown:
        raise TypeError(f"unknown turntable setting(s): {', '.join(sorted(unknown))}")
    out = replace(settings, **changes)
    if isinstance(out.frames, bool) or not isinstance(out.frames, int) or out.frames <= 0:
        raise SceneError("must be a positive whole number", file, f"{SECTION}.frames")
    for key in ("degrees", "start_angle", "fps"):
        if not math.isfinite(getattr(out, key)):
            raise SceneError("must be finite", file, f"{SECTION}.{key}")
    if out.degrees == 0.0:
        raise SceneError("must not be zero", file, f"{SECTION}.degrees")
    if out.fps <= 0.0:
        raise SceneError("must be positive", file, f"{SECTION}.fps")
    return out


# --------------------------------------------------------------------------------------------
# Orbit maths
# --------------------------------------------------------------------------------------------

def rotation(axis, degrees: float) -> np.ndarray:
    """3x3 right-handed rotation by ``degrees`` about ``axis`` (Rodrigues' formula)."""
    k = np.asarray(axis, dtype=np.float64)
    k = k / np.linalg.norm(k)
    t = math.radians(degrees)
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + math.sin(t) * kx + (1.0 - math.cos(t)) * (kx @ kx)


def orbit_scene(scene: Scene, degrees: float, light_follows: bool = False) -> Scene:
    """The scene seen from the camera turned by ``degrees`` about ``up`` through ``look_at``.

    Whole turns (0, ±360, ...) return ``scene`` itself, so frame 0 is bit-for-bit a plain
    render. With ``light_follows`` the lights' positions and directions turn the same way.
    """
    if math.remainder(degrees, 360.0) == 0.0:
        return scene
    cam = scene.camera
    rot = rotation(cam.up, degrees)
    pivot = np.asarray(cam.look_at, dtype=np.float64)

    def turn_point(p):
        return _vec(pivot + rot @ (np.asarray(p, dtype=np.float64) - pivot))

    def turn_light(light: Light) -> Light:
        return replace(light, position=turn_point(light.position),
                       direction=_vec(rot @ np.asarray(light.direction, dtype=np.float64)))

    out = scene.with_camera(position=turn_point(cam.position))
    if light_follows:
        out = replace(out, lights=tuple(turn_light(light) for light in scene.lights))
    return out


def _vec(a) -> tuple[float, float, float]:
    return (float(a[0]), float(a[1]), float(a[2]))


# --------------------------------------------------------------------------------------------
# Rendering
# --------------------------------------------------------------------------------------------

def frame_scene(scene: Scene, index: int, settings: TurntableSettings) -> tuple[float, Scene]:
    """(angle, scene as seen by frame ``index``)."""
    angle = settings.angle(index)
    return angle, orbit_scene(scene, angle, settings.light_follows)


def render_frame(prepared: Prepared, index: int, settings: TurntableSettings,
                 options: RenderOptions | None = None, stats=None) -> tuple[float, np.ndarray]:
    """Render frame ``index`` (0-based) of the turntable of ``prepared.scene``.

    Returns (angle in degrees, (H, W, 3) float32 linear RGB). Only the view (and, with
    ``light_follows``, the lights) changes between frames: geometry, normals and the Embree
    scene are the prepared ones. ``stats``: a render.RenderStats to add the frame's counts to.
    """
    angle, view = frame_scene(prepared.scene, index, settings)
    return angle, render(view, options=options, prepared=prepared, stats=stats)


def turntable(scene: Scene, frames: int | None = None, degrees: float | None = None,
              start_angle: float | None = None, light_follows: bool | None = None, *,
              options: RenderOptions | None = None, prepared: Prepared | None = None,
              indices: Iterable[int] | None = None) -> Iterator[tuple[float, np.ndarray]]:
    """Yield ``(angle, image)`` for each frame of a turntable of ``scene``.

    Arguments left as None come from the scene's ``turntable:`` section, else the defaults
    (36 frames, 360 degrees, start 0, lights fixed in the world). The scene is prepared once
    (or pass ``prepared``) when the first frame is asked for; ``indices`` renders only those
    frames, in that order. Bad settings raise SceneError here, before anything is rendered.
    """
    settings = settings_from_scene(scene, frames=frames, degrees=degrees,
                                   start_angle=start_angle, light_follows=light_follows)
    order = list(range(settings.frames) if indices is None else indices)
    for i in order:
        settings.angle(i)   # IndexError now for a frame the turntable does not have

    def frames_of(prepared):
        prepared = _prepared_for(scene, prepared)
        for i in order:
            yield render_frame(prepared, i, settings, options)

    return frames_of(prepared)


def _prepared_for(scene: Scene, prepared: Prepared | None) -> Prepared:
    """``prepared`` (built once, or now) with ``scene`` as its base scene: callers may pass a
    preparation of the same geometry under other image settings (CLI overrides)."""
    if prepared is None:
        return prepare(scene)
    if prepared.scene is scene:
        return prepared
    return replace(prepared, scene=scene)


# --------------------------------------------------------------------------------------------
# A folder of frames, a contact sheet and a GIF
# --------------------------------------------------------------------------------------------

def frame_name(index: int, frames: int, fmt: str) -> str:
    """``frame_007.png``: zero-padded to 3 digits, or more when ``frames`` needs them."""
    digits = max(3, len(str(frames - 1)))
    return f"frame_{index:0{digits}d}.{fmt}"


def manifest(scene: Scene, settings: TurntableSettings, fmt: str, options: RenderOptions,
             float32: bool = False, bit_depth: int = config.DEFAULT_PNG_BIT_DEPTH,
             exposure: float = 0.0, display: str = config.DEFAULT_DISPLAY) -> dict:
    """What the frames in a folder were rendered from (JSON-ready); ``--resume`` refuses a
    folder whose manifest differs in any of it."""
    from .geometry import scene_inputs

    info = {
        "scene": str(Path(scene.path).resolve()) if scene.path else "",
        # the scene file, meshes, MTL files and textures: a change to any voids the frames
        "inputs_sha256": {str(p): _sha256(p) for p in scene_inputs(scene)},
        "frames": settings.frames, "degrees": settings.degrees,
        "start_angle": settings.start_angle, "light_follows": settings.light_follows,
        **asdict(scene.image),            # width, height, samples, background, ...
        "format": fmt, "terminator_fix": options.terminator_fix,
        "float32": bool(float32 and fmt == "exr"), "bit_depth": bit_depth if fmt == "png" else None,
        "exposure": exposure, "display": display if fmt == "png" else None,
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


def write_turntable(scene: Scene, out_dir: str | Path, settings: TurntableSettings, *,
                    fmt: str = "png", resume: bool = False, options: RenderOptions | None = None,
                    progress: bool = False, float32: bool = False,
                    bit_depth: int = config.DEFAULT_PNG_BIT_DEPTH,
                    exposure: float = 0.0, display: str = config.DEFAULT_DISPLAY,
                    prepared: Prepared | None = None, client=None, gather: bool = False,
                    video: str | None = None) -> TurntableRun:
    """Render the turntable into ``out_dir``: ``frame_000.<fmt>`` ..., ``sheet.png``,
    ``turntable.gif``, with ``video`` (``mp4`` or ``webm``) ``turntable.<video>`` (write_video),
    and ``turntable.json`` (the settings, each frame's angle, the inputs' SHA-256).

    Every file is written atomically, so a present frame is a complete one: ``resume`` skips
    frames already there (after checking the manifest matches); without it, the folder's
    frames (of any earlier run, however many) and videos are removed first and all rendered again. On KeyboardInterrupt the frame being
    rendered is dropped and TurntableInterrupted propagates; the frames before it stay.
    With a ``distributed.Client`` the frames render on its cluster (raytrace/batch.py: written
    by the workers, or with ``gather`` sent back and written here).
    """
    if fmt not in FORMATS:
        raise SceneError(f"unknown frame format '{fmt}' (expected {' or '.join(FORMATS)})", "", "format")
    if video is not None:
        check_video(video)
    options = options or RenderOptions()
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise SceneError("output must be a folder", str(out))
    out.mkdir(parents=True, exist_ok=True)
    info = manifest(scene, settings, fmt, options, float32, bit_depth, exposure, display)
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
    if todo and client is None:
        prepared = _prepared_for(scene, prepared)
    t1 = time.perf_counter()

    previews: dict[int, np.ndarray] = {}
    rendered: list[int] = []
    empty: list[int] = []
    bar = _progress(settings.frames, len(skipped), progress)
    try:
        if client is not None:  # each worker prepares the scene itself; previews read back below
            from .batch import render_frames_on_cluster

            render_frames_on_cluster(client, scene, settings, {i: out / names[i] for i in todo},
                                     options=options, float32=float32, bit_depth=bit_depth,
                                     exposure=exposure, display=display, gather=gather,
                                     done=rendered, bar=bar)
        for i in todo if client is None else ():
            stats = RenderStats()
            _, image = render_frame(prepared, i, settings, options, stats=stats)
            if stats.rays["primary"] and not stats.work["hits"]:
                empty.append(i)
            write_image(out / names[i], image, float32=float32, bit_depth=bit_depth,
                        exposure=exposure, display=display)
            # previews show what the frames show (skipped frames are read back exposed)
            previews[i] = preview(image * np.float32(2.0 ** exposure) if exposure else image)
            rendered.append(i)
            bar.update(1)
    except KeyboardInterrupt:
        raise TurntableInterrupted(rendered, skipped, settings.frames) from None
    finally:
        bar.close()
    t2 = time.perf_counter()

    write_previews(out, names, settings.fps, previews, video)
    t3 = time.perf_counter()
    return TurntableRun(rendered, skipped, t1 - t0, t2 - t1, t3 - t2, empty)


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


# --------------------------------------------------------------------------------------------
# Video: H.264 or VP9 through PyAV (FFmpeg's libraries, shipped in its wheel)
# --------------------------------------------------------------------------------------------

VIDEO_FILES = {"mp4": "turntable.mp4", "webm": "turntable.webm"}
# FFmpeg encoder, its options (constant quality: config.VIDEO_CRF), pixel format
_ENCODERS = {"mp4": ("libx264", {"crf": str(config.VIDEO_H264_CRF), "preset": "medium"}),
             "webm": ("libvpx-vp9", {"crf": str(config.VIDEO_VP9_CRF), "b:v": "0",
                                     "row-mt": "1", "deadline": "good", "cpu-used": "4"})}


def check_video(video: str) -> None:
    """SceneError unless ``video`` is a known kind and PyAV can write it."""
    if video not in VIDEO_FILES:
        raise SceneError(f"unknown video format '{video}' (expected {' or '.join(VIDEO_FILES)})", "", "video")
    _av()


def _av():
    try:
        import av
    except ImportError:
        raise SceneError("--video needs PyAV: pip install av (or the project's [video] extra)",
                         "", "video") from None
    return av


def display_pixels(path: Path) -> np.ndarray:
    """(H, W, 3) uint8 sRGB pixels of a frame file as it shows: a PNG's own values (16-bit ones
    rounded to 8; alpha composited over black), an EXR's linear values clipped to [0, 1] and
    sRGB-encoded like a PNG frame."""
    buf = oiio.ImageBuf(str(path))
    if path.suffix.lower() == ".png":
        px = np.asarray(buf.get_pixels(oiio.FLOAT), dtype=np.float32)
        if px.shape[2] == 4:          # a PNG stores colour un-premultiplied
            px = px[:, :, :3] * px[:, :, 3:]
    else:
        lin = np.clip(np.asarray(buf.get_pixels(oiio.FLOAT), dtype=np.float32)[:, :, :3], 0.0, 1.0)
        px = np.asarray(to_display(_to_buf(lin)).get_pixels(oiio.FLOAT), dtype=np.float32)
    if buf.has_error:
        raise SceneError(f"cannot read frame: {buf.geterror()}", str(path))
    return np.clip(np.rint(px[:, :, :3] * 255.0), 0, 255).astype(np.uint8)


def write_video(path: str | Path, frames: list[Path], fps: float, video: str) -> None:
    """A video of the frame files ``frames`` at ``fps`` (a rational close to it): ``mp4`` is
    H.264 (libx264), ``webm`` VP9 (libvpx-vp9), both yuv420p (4:2:0 chroma, so a frame of odd
    width or height is padded by repeating its last column or row), BT.709 matrix, limited
    range, tagged sRGB transfer; constant quality (config.VIDEO_H264_CRF, VIDEO_VP9_CRF).
    The pixels are the frames' as they show (display_pixels). Written to a temporary name,
    then renamed."""
    from fractions import Fraction

    av = _av()
    from av.video.reformatter import ColorRange, Colorspace

    path = Path(path)
    codec, options = _ENCODERS[video]
    first = display_pixels(Path(frames[0]))
    h, w = first.shape[:2]
    ew, eh = w + w % 2, h + h % 2
    with atomic_output(path) as tmp:
        with av.open(tmp, "w") as container:
            stream = container.add_stream(codec, rate=Fraction(fps).limit_denominator(1001))
            stream.width, stream.height, stream.pix_fmt = ew, eh, "yuv420p"
            stream.options = options
            cc = stream.codec_context
            cc.colorspace, cc.color_primaries, cc.color_trc, cc.color_range = 1, 1, 13, 1  # BT.709, sRGB, tv
            for k, name in enumerate(frames):
                rgb = first if k == 0 else display_pixels(Path(name))
                if rgb.shape[:2] != (h, w):
                    raise SceneError(f"frame is {rgb.shape[1]}x{rgb.shape[0]}, not {w}x{h} like the first",
                                     str(name))
                if (ew, eh) != (w, h):
                    rgb = np.pad(rgb, ((0, eh - h), (0, ew - w), (0, 0)), mode="edge")
                frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(rgb), format="rgb24")
                frame = frame.reformat(format="yuv420p", dst_colorspace=Colorspace.ITU709,
                                       dst_color_range=ColorRange.MPEG)
                frame.pts = k
                for packet in stream.encode(frame):
                    container.mux(packet)
            for packet in stream.encode():
                container.mux(packet)


class TurntableInterrupted(KeyboardInterrupt):
    """Ctrl-C during ``write_turntable``: which frames are complete on disk."""

    def __init__(self, rendered: list[int], skipped: list[int], frames: int):
        super().__init__(f"{len(rendered) + len(skipped)} of {frames} frames complete")
        self.rendered, self.skipped, self.frames = rendered, skipped, frames


def _check_manifest(path: Path, expected: dict) -> None:
    try:
        found = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise SceneError(f"cannot read the manifest of the frames to resume: {exc}", str(path)) from None
    for key, value in expected.items():
        if key == "angles":
            continue  # follows from frames, degrees and start_angle, compared on their own
        if found.get(key) != value:
            if key == "inputs_sha256":
                before = found.get(key) if isinstance(found.get(key), dict) else {}
                changed = [f for f in sorted(set(value) | set(before)) if before.get(f) != value.get(f)]
                what = "the scene file" if changed[0] == expected["scene"] else changed[0]
                raise SceneError(f"--resume: {what} changed since these frames were rendered; "
                                 "use another output folder, or drop --resume", str(path), key)
            raise SceneError(f"--resume: these frames were rendered with {key} = {found.get(key)!r}, "
                             f"not {value!r}; use another output folder, or drop --resume",
                             str(path), key)


def _progress(total: int, done: int, enabled: bool):
    """A tqdm bar (frames done, rate, ETA) on stderr, or a silent stand-in."""
    if not enabled:
        return _NoBar()
    from tqdm import tqdm

    return tqdm(total=total, initial=done, unit="frame", desc="turntable", file=sys.stderr,
                dynamic_ncols=True, smoothing=0.1)


class _NoBar:
    def update(self, n=1):
        pass

    def close(self):
        pass


def preview(image: np.ndarray, size: int = config.TURNTABLE_PREVIEW_SIZE) -> np.ndarray:
    """The frame downsized (OpenImageIO's resize) so its longer side is at most ``size``."""
    h, w = image.shape[:2]
    scale = min(1.0, size / max(w, h))
    if scale == 1.0:
        return np.ascontiguousarray(image[:, :, :3], dtype=np.float32)
    tw, th = max(1, round(w * scale)), max(1, round(h * scale))
    return _resize(image[:, :, :3], tw, th)


def sheet_grid(n: int) -> tuple[int, int]:
    """(columns, rows) of the contact sheet of ``n`` frames: the squarest grid that holds them."""
    cols = math.ceil(math.sqrt(n))
    return cols, math.ceil(n / cols)


def contact_sheet(frames: list[np.ndarray], gap_color=config.TURNTABLE_SHEET_GAP_COLOR,
                  gap: int = config.TURNTABLE_SHEET_GAP) -> np.ndarray:
    """All frames in a grid, row by row from the top left (OpenImageIO's paste), linear RGB."""
    h = max(f.shape[0] for f in frames)
    w = max(f.shape[1] for f in frames)
    cols, rows = sheet_grid(len(frames))
    spec = oiio.ImageSpec(cols * w + (cols + 1) * gap, rows * h + (rows + 1) * gap, 3, oiio.FLOAT)
    sheet = oiio.ImageBuf(spec)
    oiio.ImageBufAlgo.fill(sheet, tuple(float(c) for c in gap_color))
    for k, f in enumerate(frames):
        r, c = divmod(k, cols)
        if not oiio.ImageBufAlgo.paste(sheet, gap + c * (w + gap), gap + r * (h + gap), 0, 0, _to_buf(f)):
            raise RuntimeError(f"OpenImageIO paste failed: {sheet.geterror()}")
    return np.asarray(sheet.get_pixels(oiio.FLOAT), dtype=np.float32)


def write_gif(path: str | Path, frames: list[np.ndarray], fps: float) -> None:
    """An animated, looping GIF of linear frames (sRGB-encoded, 8-bit) through OpenImageIO's
    GIF writer, one subimage per frame; written to a temporary name, then renamed."""
    path = Path(path)
    h, w = frames[0].shape[:2]
    spec = oiio.ImageSpec(w, h, 3, oiio.UINT8)
    # GIF frame delay: OpenImageIO reads FramesPerSecond as a rational and rounds to centiseconds
    num, den = _rational(fps)
    spec.attribute("FramesPerSecond", oiio.TypeDesc("rational"), (num, den))
    spec.attribute("gif:LoopCount", 0)  # 0: loop forever
    with atomic_output(path) as tmp:
        gif = oiio.ImageOutput.create(tmp)
        if gif is None or not gif.supports("multiimage"):
            raise SceneError("this OpenImageIO cannot write animated GIFs", str(path))
        ok = gif.open(tmp, [spec] * len(frames))
        for k, f in enumerate(frames):
            if k > 0:
                ok = ok and gif.open(tmp, spec, "AppendSubimage")
            if f.shape[:2] != (h, w):  # frames of a run all have one size; guard resumed ones
                f = _resize(f, w, h)
            pixels = to_display(_to_buf(np.clip(f, 0.0, 1.0))).get_pixels(oiio.UINT8)
            ok = ok and gif.write_image(pixels)
        ok = gif.close() and ok
        if not ok:
            raise SceneError(f"cannot write GIF: {gif.geterror() or oiio.geterror()}", str(path))


def _rational(fps: float) -> tuple[int, int]:
    if float(fps).is_integer():
        return int(fps), 1
    return round(fps * 1000), 1000


def _resize(image: np.ndarray, w: int, h: int) -> np.ndarray:
    """``image`` resized to w x h by OpenImageIO, with the preview filter."""
    small = oiio.ImageBufAlgo.resize(_to_buf(image), filtername=config.TURNTABLE_PREVIEW_FILTER,
                                     roi=oiio.ROI(0, w, 0, h, 0, 1, 0, 3))
    if small.has_error:
        raise RuntimeError(f"OpenImageIO resize failed: {small.geterror()}")
    return np.asarray(small.get_pixels(oiio.FLOAT), dtype=np.float32)


def _to_buf(pixels: np.ndarray) -> "oiio.ImageBuf":
    pixels = np.ascontiguousarray(pixels, dtype=np.float32)
    h, w, c = pixels.shape
    buf = oiio.ImageBuf(oiio.ImageSpec(w, h, c, oiio.FLOAT))
    buf.set_pixels(oiio.ROI(0, w, 0, h, 0, 1, 0, c), pixels)
    return buf


# --------------------------------------------------------------------------------------------
# The ``raytrace turntable`` sub-command
# --------------------------------------------------------------------------------------------

def add_command(subparsers) -> None:
    import argparse

    from .batch import add_cluster_flags
    from .cli import add_image_flags, add_output_flags

    p = subparsers.add_parser("turntable", help="render a ring of views around the scene "
                              "(frames, a contact sheet and a GIF)")
    p.add_argument("scene", help="the YAML scene file")
    p.add_argument("-o", "--output", required=True, help="output folder")
    p.add_argument("--frames", type=int, help=f"number of frames (turntable.frames; "
                   f"default {config.DEFAULT_TURNTABLE_FRAMES})")
    p.add_argument("--degrees", type=float, help="total orbit in degrees (turntable.degrees; "
                   f"default {config.DEFAULT_TURNTABLE_DEGREES:g})")
    p.add_argument("--start-angle", type=float, help="angle of frame 0 in degrees (turntable.start_angle; default 0)")
    p.add_argument("--light-follows", action=argparse.BooleanOptionalAction, default=None,
                   help="turn the lights with the camera (a headlight) instead of keeping them "
                        "fixed in the world (turntable.light_follows)")
    p.add_argument("--fps", type=float, help=f"GIF and video frame rate (turntable.fps; default {config.DEFAULT_TURNTABLE_FPS:g})")
    p.add_argument("--format", choices=FORMATS, default="png", help="frame files: png (sRGB) or exr (linear)")
    p.add_argument("--video", choices=tuple(VIDEO_FILES),
                   help="also write turntable.mp4 (H.264) or turntable.webm (VP9) of the frames, at --fps")
    p.add_argument("--resume", action="store_true", help="skip frames already written in the output folder")
    p.add_argument("--quiet", action="store_true", help="no progress bar and no summary")
    add_cluster_flags(p)
    add_image_flags(p)
    add_output_flags(p)
    p.set_defaults(func=cmd_turntable)


def cmd_turntable(args) -> int:
    from .cli import output_settings, render_options, scene_with_overrides

    scene = scene_with_overrides(args)
    for flag, value in (("frames", args.frames), ("fps", args.fps)):
        if value is not None and value <= 0:
            raise SceneError(f"--{flag} must be positive", args.scene, f"{SECTION}.{flag}")
    if args.degrees == 0.0:
        raise SceneError("--degrees must not be zero", args.scene, f"{SECTION}.degrees")
    settings = settings_from_scene(scene, frames=args.frames, degrees=args.degrees,
                                   start_angle=args.start_angle, light_follows=args.light_follows,
                                   fps=args.fps)
    progress = not args.quiet and sys.stderr.isatty()
    out = output_settings(args)
    from .batch import connect

    try:
        with connect(args.scheduler, args.workers) as client:   # None: render here
            run = write_turntable(scene, args.output, settings, fmt=args.format, resume=args.resume,
                                  options=render_options(args), progress=progress, float32=out["float32"],
                                  bit_depth=out["bit_depth"], exposure=out["exposure"],
                                  display=out["display"], client=client, gather=args.gather,
                                  video=args.video)
    except TurntableInterrupted as stop:
        done = len(stop.rendered) + len(stop.skipped)
        print(f"raytrace: interrupted: {done} of {stop.frames} frames are complete in "
              f"{args.output}; run again with --resume to finish", file=sys.stderr)
        return 130
    if run.empty:
        from .cli import describe_camera

        first = orbit_scene(scene, settings.angle(run.empty[0]), settings.light_follows).camera
        log.warning("%s: nothing in view in %d of the %d frames rendered: no ray of the camera hit an "
                    "object (frame %d: %s)", args.scene, len(run.empty), len(run.rendered), run.empty[0],
                    describe_camera(first))
    if not args.quiet:
        per = run.render_seconds / len(run.rendered) if run.rendered else 0.0
        print(f"turntable: {len(run.rendered)} frames rendered, {len(run.skipped)} already there "
              f"(of {settings.frames}) in {args.output}; set-up {run.setup_seconds:.2f} s, "
              f"{per:.3f} s per frame, sheet and GIF{' and video' if args.video else ''} "
              f"{run.preview_seconds:.2f} s")
    return 0
