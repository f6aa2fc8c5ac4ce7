"""The render: prepare.py (once per scene), tiles.py (tile sizing, the thread pool, the NaN guard),
shade.py (the per-stage pipeline), fused.py and tile_kernel.py (one compiled call per tile),
adaptive.py, aov.py, options.py, render.py (``raytrace.render``), info.py, warmup.py."""
