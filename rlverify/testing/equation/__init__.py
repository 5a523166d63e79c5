"""Checking one equation: :func:`check_equation`, what it returns (:class:`CheckReport`) and what
it raises (:class:`EquationMismatch`, with each :class:`Failure` and the :class:`Diagnosis` of a
known bug). The sibling of :mod:`rlverify.testing.update`, the step-level kit; what both share is
in ``rlverify.testing._core``."""

from rlverify.testing.equation.check import check_equation
from rlverify.testing.equation.results import CheckReport, Diagnosis, EquationMismatch, Failure

__all__ = ["CheckReport", "Diagnosis", "EquationMismatch", "Failure", "check_equation"]
