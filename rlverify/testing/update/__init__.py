"""Checking whole update steps: :func:`check_update`, the :class:`Batch` a step receives, and the
:class:`Conventions` of other libraries' batch layouts."""

from rlverify.testing.update.batch import Batch, Conventions
from rlverify.testing.update.check import StepDiagnosis, UpdateMismatch, UpdateReport, check_update

__all__ = [
    "Batch",
    "Conventions",
    "StepDiagnosis",
    "UpdateMismatch",
    "UpdateReport",
    "check_update",
]
