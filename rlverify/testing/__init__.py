"""The conformance kit: check your own implementation of a handout equation against the reference.

:mod:`rlverify.testing.strategies` holds the public Hypothesis strategies of the equations' inputs.
"""

from __future__ import annotations

from rlverify.testing import strategies

__all__ = ["strategies"]
