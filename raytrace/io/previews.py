"""Previews of a folder of frames: downsized frames, a contact sheet, an animated GIF (OpenImageIO)
and a video (H.264 or VP9 through PyAV, FFmpeg's libraries shipped in its wheel)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import OpenImageIO as oiio

from .. import config
from ..errors import InputError, OutputError
from .atomic import atomic_output
from .images import buffer, to_display

VIDEO_FILES = {"mp4": "turntable.mp4", "webm": "turntable.webm"}


# FFmpeg encoder, its options (constant quality: config.VIDEO_CRF), pixel format
_ENCODERS = {"mp4": ("libx264", {"crf": str(config.VIDEO_H264_CRF), "preset": "medium"}),
             "webm": ("libvpx-vp9", {"crf": str(config.VIDEO_VP9_CRF), "b:v": "0",
                                     "row-mt": "1", "deadline": "good", "cpu-used": "4"})}


def check_video(video: str) -> None:
    """InputError unless ``video`` is a known kind and PyAV can write it."""
    if video not in VIDEO_FILES:
        raise InputError(f"unknown video format '{video}' (expected {' or '.join(VIDEO_FILES)})",
                         "", "video")
    _av()


def _av():
    try:
        import av
    except ImportError:
        raise InputError("--video needs PyAV: pip install av (or the project's [video] extra)",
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
        px = np.asarray(to_display(_rgb_buffer(lin)).get_pixels(oiio.FLOAT), dtype=np.float32)
    if buf.has_error:
        raise InputError(f"cannot read frame: {buf.geterror()}", str(path))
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
            # BT.709, sRGB, tv
            cc.colorspace, cc.color_primaries, cc.color_trc, cc.color_range = 1, 1, 13, 1
            for k, name in enumerate(frames):
                rgb = first if k == 0 else display_pixels(Path(name))
                if rgb.shape[:2] != (h, w):
                    raise InputError(f"frame is {rgb.shape[1]}x{rgb.shape[0]}, not {w}x{h} like "
                                     "the first",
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
        if not oiio.ImageBufAlgo.paste(sheet, gap + c * (w + gap), gap + r * (h + gap), 0, 0,
                                       _rgb_buffer(f)):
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
            raise InputError("this OpenImageIO cannot write animated GIFs", str(path))
        ok = gif.open(tmp, [spec] * len(frames))
        for k, f in enumerate(frames):
            if k > 0:
                ok = ok and gif.open(tmp, spec, "AppendSubimage")
            if f.shape[:2] != (h, w):  # frames of a run all have one size; guard resumed ones
                f = _resize(f, w, h)
            pixels = to_display(_rgb_buffer(np.clip(f, 0.0, 1.0))).get_pixels(oiio.UINT8)
            ok = ok and gif.write_image(pixels)
        ok = gif.close() and ok
        if not ok:
            raise OutputError(f"cannot write GIF: {gif.geterror() or oiio.geterror()}", str(path))


def _rational(fps: float) -> tuple[int, int]:
    if float(fps).is_integer():
        return int(fps), 1
    return round(fps * 1000), 1000


def _resize(image: np.ndarray, w: int, h: int) -> np.ndarray:
    """``image`` resized to w x h by OpenImageIO, with the preview filter."""
    small = oiio.ImageBufAlgo.resize(_rgb_buffer(image), filtername=config.TURNTABLE_PREVIEW_FILTER,
                                     roi=oiio.ROI(0, w, 0, h, 0, 1, 0, 3))
    if small.has_error:
        raise RuntimeError(f"OpenImageIO resize failed: {small.geterror()}")
    return np.asarray(small.get_pixels(oiio.FLOAT), dtype=np.float32)


def _rgb_buffer(pixels: np.ndarray) -> "oiio.ImageBuf":
    """images.buffer of (H, W, 3) linear pixels (any layout)."""
    return buffer(np.ascontiguousarray(pixels, dtype=np.float32), None)
