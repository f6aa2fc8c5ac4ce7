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
(the unit of work for batch schedulers); folder.py writes frames, a contact sheet and a GIF to a
folder, resumably. The settings of the ``turntable:`` section are validated here only
(settings_from_scene, check_overrides), for the command, the batches and the API alike.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Iterable, Iterator

import numpy as np

from .. import config
from ..errors import InputError
from ..pipeline.options import RenderOptions
from ..pipeline.prepare import Prepared, prepare
from ..pipeline.render import render
from ..scene.model import Light, Scene
from ..scene.validate import Reader

SECTION = "turntable"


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
    settings = TurntableSettings(**read_settings(Reader(scene.path), scene.extra.get(SECTION),
                                                 SECTION))
    return check_overrides(settings, scene.path, **overrides)


SETTING_KEYS = ("frames", "degrees", "start_angle", "light_follows", "fps")


def read_settings(r: Reader, value, key: str, extra: tuple[str, ...] = ()) -> dict:
    """The turntable settings of the mapping ``value`` found at ``key`` (a scene's
    ``turntable:``, a batch job's ``jobs[i].turntable``), validated: errors name ``key.<setting>``.
    Keys in ``extra`` are allowed and left to the caller."""
    d = r.mapping(value, key, SETTING_KEYS + extra)
    kw = {}
    if "frames" in d:
        kw["frames"] = r.number(d["frames"], f"{key}.frames", positive=True, integer=True)
    if "degrees" in d:
        kw["degrees"] = r.number(d["degrees"], f"{key}.degrees")
        if kw["degrees"] == 0.0:
            r.fail(f"{key}.degrees", "must not be zero")
    if "start_angle" in d:
        kw["start_angle"] = r.number(d["start_angle"], f"{key}.start_angle")
    if "light_follows" in d:
        kw["light_follows"] = r.boolean(d["light_follows"], f"{key}.light_follows")
    if "fps" in d:
        kw["fps"] = r.number(d["fps"], f"{key}.fps", positive=True)
    return kw


def check_overrides(settings: TurntableSettings, file: str = "", **overrides) -> TurntableSettings:
    """``settings`` with the given values (those not None) replaced, validated like the YAML."""
    changes = {k: v for k, v in overrides.items() if v is not None}
    unknown = set(changes) - set(TurntableSettings.__dataclass_fields__)
    if unknown:
        raise TypeError(f"unknown turntable setting(s): {', '.join(sorted(unknown))}")
    out = replace(settings, **changes)
    if isinstance(out.frames, bool) or not isinstance(out.frames, int) or out.frames <= 0:
        raise InputError("must be a positive whole number", file, f"{SECTION}.frames")
    for key in ("degrees", "start_angle", "fps"):
        if not math.isfinite(getattr(out, key)):
            raise InputError("must be finite", file, f"{SECTION}.{key}")
    if out.degrees == 0.0:
        raise InputError("must not be zero", file, f"{SECTION}.degrees")
    if out.fps <= 0.0:
        raise InputError("must be positive", file, f"{SECTION}.fps")
    return out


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
    frames, in that order. Bad settings raise InputError here, before anything is rendered.
    """
    settings = settings_from_scene(scene, frames=frames, degrees=degrees,
                                   start_angle=start_angle, light_follows=light_follows)
    order = list(range(settings.frames) if indices is None else indices)
    for i in order:
        settings.angle(i)   # IndexError now for a frame the turntable does not have

    def frames_of(prepared):
        prepared = prepared_for(scene, prepared)
        for i in order:
            yield render_frame(prepared, i, settings, options)

    return frames_of(prepared)


def prepared_for(scene: Scene, prepared: Prepared | None) -> Prepared:
    """``prepared`` (built once, or now) with ``scene`` as its base scene: callers may pass a
    preparation of the same geometry under other image settings (CLI overrides)."""
    return prepare(scene) if prepared is None else prepared.for_scene(scene)
