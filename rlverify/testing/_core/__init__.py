"""What the equation-level kit (``check_equation``) and the step-level kit (``check_update``) share:
the Hypothesis settings of a search and the thread guard around it, the failure and diagnosis types,
the formatting of arrays, the watch on in-place writes, the signature check that runs before any
value, the slack at which a bug hypothesis must explain a failure, and the replay :class:`Batch`
(built by the shared :class:`~rlverify.testing.Conventions`, received by a step).

Internal: the public names are in :mod:`rlverify.testing`. Nothing here knows a particular equation
or step algorithm.
"""

from __future__ import annotations

from rlverify.testing._core.batch import Batch
from rlverify.testing._core.failures import (
    HYPOTHESIS_SLACK,
    Counterexample,
    Diagnosis,
    counterexamples,
    kind_classes,
)
from rlverify.testing._core.formatting import array_text, shape_list, warned
from rlverify.testing._core.search import search_settings, single_threaded, without_local_constants
from rlverify.testing._core.signature import SignatureMismatch, signature_mismatch
from rlverify.testing._core.writes import WriteWatch, writes_can_be_watched

__all__ = [
    "HYPOTHESIS_SLACK",
    "Batch",
    "Counterexample",
    "Diagnosis",
    "SignatureMismatch",
    "WriteWatch",
    "array_text",
    "counterexamples",
    "kind_classes",
    "search_settings",
    "shape_list",
    "signature_mismatch",
    "single_threaded",
    "warned",
    "without_local_constants",
    "writes_can_be_watched",
]
