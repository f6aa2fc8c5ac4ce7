"""Image regression testing: ``assert_image_matches(render, reference)`` and a pytest plugin.

- :mod:`.reference`: :func:`assert_image_matches` and :func:`stored_as`, usable without pytest;
- :mod:`.plugin`: the pytest plugin (the ``assert_image_matches`` fixture,
  ``--update-references``, the failure page), loaded through the ``pytest11`` entry point;
- :mod:`.suite`, :mod:`.perturb`: the project's own regression suite (its scenes, the reference
  render settings, the changes its references must catch);
- :mod:`.scenes`: scene builders shared by the project's tests and tools;
- :mod:`.stress`: the numerical-stability cases (tools/stress.py, tests/test_stability.py);
- :mod:`.benchmarks`: the dated reports the tools write under docs/benchmarks/.

The names below are importable from ``raytrace.testing`` itself; ``stress`` and ``benchmarks``
are imported only by those who use them.
"""

from .perturb import PERTURBATIONS, perturbation, perturbations, rotate_light
from .reference import (
                        HALF_STEP,
                        REFERENCE_FORMATS,
                        ReferenceMissing,
                        assert_image_matches,
                        safe_file_name,
                        stored_as,
                        within_half_float,
)
from .suite import reference_scene, render_reference

__all__ = ["HALF_STEP", "PERTURBATIONS", "REFERENCE_FORMATS", "ReferenceMissing",
           "assert_image_matches",
           "perturbation", "perturbations", "reference_scene", "render_reference", "rotate_light",
           "safe_file_name", "stored_as", "within_half_float"]
