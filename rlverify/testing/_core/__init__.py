"""What the equation-level kit (``check_equation``) and the step-level kit (``check_update``) share:
the Hypothesis settings of a search and the thread guard around it, the failure and diagnosis types,
the formatting of arrays, and the watch on in-place writes.

Internal: the public names are in :mod:`rlverify.testing`. Nothing here knows an equation or a step.
"""

from __future__ import annotations

from rlverify.testing._core.failures import Counterexample, Diagnosis, counterexamples, kind_classes
from rlverify.testing._core.formatting import array_text, shape_list, warned
from rlverify.testing._core.search import search_settings, single_threaded, without_local_constants
from rlverify.testing._core.writes import WriteWatch, writes_can_be_watched

__all__ = [
    "Counterexample",
    "Diagnosis",
    "WriteWatch",
    "array_text",
    "counterexamples",
    "kind_classes",
    "search_settings",
    "shape_list",
    "single_threaded",
    "warned",
    "without_local_constants",
    "writes_can_be_watched",
]
