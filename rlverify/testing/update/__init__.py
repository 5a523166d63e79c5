"""Checking whole update steps: :func:`check_update`, the :class:`Batch` a step receives, the
:class:`StepContext` a step may ask for, and the :class:`Conventions` of other libraries' batch
layouts."""

from rlverify.registry.steps.wiring import TargetUpdate
from rlverify.testing._core import Batch
from rlverify.testing.conventions import Conventions
from rlverify.testing.update.check import check_update
from rlverify.testing.update.context import StepContext, StepNoise
from rlverify.testing.update.report import StepDiagnosis, UpdateMismatch, UpdateReport

__all__ = [
    "Batch",
    "Conventions",
    "StepContext",
    "StepDiagnosis",
    "StepNoise",
    "TargetUpdate",
    "UpdateMismatch",
    "UpdateReport",
    "check_update",
]
