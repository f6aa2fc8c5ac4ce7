"""One compiled call per tile (tile_kernel.py) on the Embree 4 path: its arguments, made once per
frame, and when a render takes that path rather than the per-stage pipeline (shade.py)."""

from __future__ import annotations

import functools
import os
import time
import weakref

import numpy as np

from .. import config
from ..camera import CameraFrame
from ..lights import directional_rows
from . import tile_counters as _tile
from .options import RenderOptions, RenderStats
from .prepare import Prepared
from .tiles import report_non_finite
from .warmup import announce_compilation

F32 = np.float32
# FusedCall._resolve: {accelerator: {argument types and settings: tile kernel}}
_KERNELS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
# what aot.render_tile's answer depends on besides the argument types (aot.enabled, the kernel
# folder: aot.kernel_dir and io/cache.cache_dir)
_AOT_ENVIRONMENT = ("RAYTRACE_AOT", "RAYTRACE_KERNEL_DIR", "RAYTRACE_CACHE_DIR",
                    "XDG_CACHE_HOME", "HOME")
_N_COUNTERS, _N_STAGES = _tile.N_COUNTERS, len(_tile.STAGES)
# NPY_ARRAY_C_CONTIGUOUS | NPY_ARRAY_ALIGNED | NPY_ARRAY_WRITEABLE (numpy/ndarraytypes.h)
_SPEC_FLAGS = 0x0001 | 0x0100 | 0x0400


def fused_reason(prepared: Prepared, options: RenderOptions) -> str | None:
    """Why a render stays on the per-stage pipeline (render_tile), or None when it runs one
    compiled call per tile (tile_kernel.py)."""
    scene = prepared.scene
    if prepared.accel.path != "embree4":
        return "embreex ray path"
    if scene.image.aovs or scene.image.alpha:
        return "AOVs/alpha"
    if np.dtype(options.dtype) != np.float32:
        return "float64"
    if prepared.plan.gooch:
        return "Gooch materials"
    return None


def pipeline_description(prepared: Prepared, options: RenderOptions) -> str:
    """The ray path and the pipeline a render runs, one line (``--stats``, ``raytrace info``)."""
    reason = fused_reason(prepared, options)
    how = "one compiled call per tile" if reason is None else f"per-stage pipeline ({reason})"
    return f"{prepared.accel.description}; {how}"


class FusedCall:
    """tile_kernel.render_tile's arguments for one frame, made once; calling it renders pixels."""

    kernel = "no kernel run"            # which one ran (aot.describe), for --stats
    # (the per-tile arguments' types, the kernel for them): aot.render_tile looks the kernel up
    # from every argument's type and the kernel folder's path, a few tenths of a millisecond of
    # Python (holding the GIL) per tile; a frame's other arguments never change
    _resolved: tuple | None = None

    def __init__(self, prepared: Prepared, frame: CameraFrame, samples: int,
                 options: RenderOptions):
        from ..camera import stratification
        from ..textures import pixel_spread

        scene, accel, geo, table, plan = (prepared.scene, prepared.accel, prepared.geometry,
                                          prepared.table, prepared.plan)
        kinds = {"directional": 0, "point": 1, "spot": 2}
        n = len(scene.lights)
        kind = np.zeros(n, np.int64)
        vec, axis, color = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3))
        cosines, shadow = np.zeros((n, 2)), np.zeros(n, np.bool_)
        pos32 = np.zeros((n, 3), F32)
        for k, light in enumerate(scene.lights):
            kind[k] = kinds[light.type]
            if light.type == "directional":
                # rounded as the per-stage path rounds them (directional_rows)
                l, c = directional_rows(tuple(light.direction), tuple(light.color),  # noqa: E741 (light vector)
                                        light.intensity, np.dtype(F32))
                vec[k], color[k] = l[0], c[0]
            else:
                vec[k] = np.subtract(light.position, geo.origin)
                pos32[k] = vec[k].astype(F32)
                color[k] = np.asarray(light.color, np.float64) * light.intensity
                if light.type == "spot":
                    axis[k] = (np.asarray(light.direction, np.float64)
                               / np.linalg.norm(light.direction))
                    cosines[k] = (np.cos(np.radians(light.outer_angle)),
                                  np.cos(np.radians(light.inner_angle)))
            shadow[k] = k in plan.shadow_lights
        smooth = geo.smooth if geo.corner_normals is not None else np.zeros_like(geo.smooth)
        corner = (geo.corner_normals if geo.corner_normals is not None
                  else np.zeros((1, 3, 3), np.float32))
        cols, rows = stratification(samples)
        background = np.asarray((0, 0, 0) if scene.image.alpha else scene.image.background, F32)
        self._done: list = []       # (counters and stage cycles, CPU seconds) of each tile
        self._accel = accel
        self.head = (accel.intersect_fn, accel.occluded_fn, accel.scene_ptr, accel.width)
        self.samples = (samples, cols, rows, config.SAMPLE_SEED, frame.width, frame.height,
                        frame.forward, frame.u, frame.v, (frame.origin - accel.origin).astype(F32))
        self.rest = (geo.records, corner, geo.prim_offset, smooth, accel.sphere_geom,
                     accel.sphere_data, geo.face_material,
                     bool(options.terminator_fix), config.SHADOW_OFFSET_RELATIVE,
                     config.SHADOW_OFFSET_ABSOLUTE,
                     table.diffuse, table.specular, table.exponent, table.phong, table.two_sided,
                     table.has_specular, np.asarray(scene.ambient, np.float64), background,
                     bool(plan.specular), bool(plan.lit), kind, vec, axis, color, cosines, shadow,
                     pos32, F32(config.SHADOW_DISTANCE_SHRINK), prepared.per_hit_color,
                     pixel_spread(scene.camera.fov, frame.height, samples),
                     *(prepared.colors.kernel_args() if prepared.colors is not None
                       else _no_colors(len(prepared.materials))))
        self._types = tuple(_array_key(a) if type(a) is np.ndarray else (type(a),)
                            for a in (*self.head, *self.samples, *self.rest))

    def arguments(self, pixels, dest, out, counters, cycles) -> tuple:
        """tile_kernel.render_tile's arguments for rendering ``pixels`` into ``out[dest]``."""
        return (*self.head, pixels, dest, *self.samples, *self.rest, out, counters, cycles)

    def tile(self, pixels: np.ndarray, dest: np.ndarray, out: np.ndarray) -> None:
        """Render ``pixels`` into ``out[dest]``, the tile's counts kept for ``collect`` (from
        any thread). A frame's tiles cost no more Python than the kernel call: a RenderStats
        per tile (dictionaries, the stage split) took about as long as the call itself on
        the 1,900-pixel tiles of a 200x150 frame."""
        counts = np.zeros(_N_COUNTERS + _N_STAGES, np.int64)     # one array for collect
        counters, cycles = counts[:_N_COUNTERS], counts[_N_COUNTERS:]
        args = self.arguments(pixels, dest, out, counters, cycles)
        key = (_array_key(pixels), _array_key(dest), _array_key(out))
        resolved = self._resolved
        if resolved is None or resolved[0] != key:
            resolved = self._resolved = (key, self._resolve(args, key))
        t = time.thread_time()
        resolved[1](*args)
        self._done.append((counts, time.thread_time() - t))   # atomic under the GIL

    def _resolve(self, args: tuple, key: tuple):
        """aot.render_tile(args) (ahead of time when it can, else Numba's), remembered for the
        frames of one scene: the look-up (every argument's type, the kernel folder) took
        0.25 ms of Python per frame. Remembered per accelerator, by the argument types and
        the settings aot.render_tile reads (so a changed RAYTRACE_AOT or kernel folder looks
        again)."""
        from . import aot

        memo = _KERNELS.setdefault(self._accel, {})
        full = (key, self._types, *(os.environ.get(name) for name in _AOT_ENVIRONMENT))
        kernel = memo.get(full)
        if kernel is None:
            kernel = memo[full] = aot.render_tile(args)
        self.kernel = aot.describe(kernel)
        return kernel

    def collect(self, stats: RenderStats) -> RenderStats:
        """Add the rays, work and stage times of the tiles rendered since the last collect to
        ``stats`` (each tile's CPU time split in the ratios of its stage cycles) and report
        any non-finite values they replaced; returns ``stats``."""
        done, self._done = self._done, []
        if not done:
            return stats
        counts = np.array([c for c, _ in done])                    # (tiles, counters + stages)
        counters = counts[:, :_N_COUNTERS].sum(axis=0).tolist()
        cycles = counts[:, _N_COUNTERS:]
        totals = cycles.sum(axis=1)
        cpu = np.array([t for _, t in done])
        share = np.divide(cpu, totals, out=np.zeros_like(cpu), where=totals > 0)
        seconds = (share @ cycles).tolist()
        stats.add(RenderStats(
            rays={"primary": counters[_tile.PRIMARY], "shadow": counters[_tile.SHADOW]},
            work={"hits": counters[_tile.HITS],
                  "interpolated_normals": counters[_tile.INTERPOLATED],
                  "light_evaluations": counters[_tile.LIGHT_EVALUATIONS],
                  "highlights": counters[_tile.HIGHLIGHTS]},
            seconds=dict(zip(_tile.STAGES, seconds, strict=True))))
        report_non_finite(counters[_tile.NON_FINITE])   # tile_kernel.py replaced them by 0
        return stats

    def __call__(self, pixels: np.ndarray, dest: np.ndarray, out: np.ndarray) -> RenderStats:
        """Render ``pixels`` into ``out[dest]``; returns the tile's RenderStats (one tile on
        its own: a frame's tiles use ``tile`` and ``collect``)."""
        self.tile(pixels, dest, out)
        return self.collect(RenderStats())


@functools.lru_cache(maxsize=16)
def _no_colors(n_materials: int) -> tuple:
    """textures.no_colors(n).kernel_args(), made once per count (30 us a frame): the kernel
    only reads them."""
    from ..textures import no_colors

    return no_colors(n_materials).kernel_args()


def _array_key(a: np.ndarray) -> tuple:
    """What aot.spec tells apart in an array (dtype, ndim, C-contiguous, aligned, writeable),
    read in three attribute look-ups (aot.spec's loop took 10 us per tile)."""
    return a.dtype.char, a.ndim, a.flags.num & _SPEC_FLAGS


def fused_placeholder_args() -> tuple:
    """tile_kernel.render_tile's arguments for no pixels at all, each of the type
    FusedCall.arguments gives (tests/test_preload.py checks them against real scenes'): a call with
    them loads the kernel (from Numba's cache, or compiles it) and renders nothing."""
    from ..textures import no_colors
    from . import tile_counters as tile

    f32, f64, i32, i64, b = np.float32, np.float64, np.int32, np.int64, np.bool_
    z = np.zeros
    head = (0, 0, 0, int(config.EMBREE_PACKET))
    pixels = z(0, i64)
    samples = (1, 1, 1, int(config.SAMPLE_SEED), 1, 1, z(3, f64), z(3, f64), z(3, f64), z(3, f32))
    rest = (z((1, 7), f32), z((1, 3, 3), f32), z(1, i64), z(1, b), z(0, i32), z((0, 4), f32),
            z(1, i32), True, 0.0, 0.0,
            z((1, 3), f32), z((1, 3), f32), z(1, f32), z(1, b), z(1, b), z(1, b), z(3, f64),
            z(3, f32), True, True, z(1, i64), z((1, 3), f64), z((1, 3), f64), z((1, 3), f64),
            z((1, 2), f64), z(1, b),
            z((1, 3), f32), F32(1.0), False, 0.0, *no_colors(1).kernel_args())
    return (*head, pixels, pixels, *samples, *rest, z((0, 3), f32), z(tile.N_COUNTERS, i64),
            z(len(tile.STAGES), i64))


@announce_compilation   # a cold cache compiles here: the line on stderr is the render's
def preload_fused_kernel() -> None:
    """Load the tile kernel now (aot.render_tile: the ahead-of-time module, built first on a
    new machine, else Numba's, with a call on no pixels), so that a render started later finds
    it loaded. Meant for a background thread (warmup.preload)."""
    from . import aot

    args = fused_placeholder_args()
    aot.render_tile(args)(*args)
