"""What tile_kernel.render_tile counts and times, without importing the kernel (or Numba): the
indices of its ``counters`` array and the names of its ``stage_cycles`` entries, so that a render
served by the ahead-of-time kernel (aot.py) reads them without loading tile_kernel.py."""

STAGES = ("rays", "intersect", "surface", "shade", "shadow", "film")
# counters[...] of render_tile
PRIMARY, SHADOW, HITS, INTERPOLATED, LIGHT_EVALUATIONS, HIGHLIGHTS, NON_FINITE = range(7)
N_COUNTERS = 7
