"""What a render is asked (RenderOptions) and what it reports (RenderStats)."""

from __future__ import annotations

import contextlib
import time
from dataclasses import dataclass, field

import numpy as np

from .. import config


@dataclass
class RenderStats:
    """Rays cast of each kind, work done (points shaded, normals interpolated, highlights
    evaluated, light evaluations) and seconds spent per stage (summed over threads)."""

    rays: dict = field(default_factory=lambda: {"primary": 0, "shadow": 0})
    work: dict = field(default_factory=lambda: {"hits": 0, "interpolated_normals": 0,
                                                "light_evaluations": 0, "highlights": 0})
    seconds: dict = field(default_factory=dict)
    path: str = ""           # the ray path and pipeline that ran (fused.pipeline_description)
    _open: list = field(default_factory=list, repr=False, compare=False)   # stages being timed

    def add(self, other: "RenderStats"):
        for mine, theirs in ((self.rays, other.rays), (self.work, other.work),
                             (self.seconds, other.seconds)):
            for k, n in theirs.items():
                mine[k] = mine.get(k, 0) + n

    @contextlib.contextmanager
    def stage(self, name: str):
        """Add this thread's CPU time inside the block to stage ``name`` (CPU time, not wall
        time, so a stage's share stays right on a loaded machine). A stage opened inside another
        pauses it: each moment counts once, for the innermost stage. One RenderStats per thread
        (per tile), as the pipelines use them."""
        now = time.thread_time()
        if self._open:
            outer, since = self._open[-1]
            self.seconds[outer] = self.seconds.get(outer, 0.0) + now - since
        self._open.append((name, now))
        try:
            yield
        finally:
            now = time.thread_time()
            _, since = self._open.pop()
            self.seconds[name] = self.seconds.get(name, 0.0) + now - since
            if self._open:
                self._open[-1] = (self._open[-1][0], now)


@dataclass(frozen=True)
class RenderOptions:
    threads: int | None = None          # None: every core
    terminator_fix: bool = True         # Hanika's shadow-terminator offset on smooth meshes
    dtype: type = np.float32  # per-hit arrays (positions, normals, light sums): float32/64
    tile_rays: int = config.TILE_RAYS
