"""rlverify's pytest plugin: the fixture ``rlverify_check``, for checks inside your own tests.

Installed with rlverify (entry point ``pytest11``, name ``rlverify``), so the fixture is there in
every test without an import::

    def test_my_target(rlverify_check):
        rlverify_check.equation("dqn_td_target", my_td_target)

    def test_my_step(rlverify_check):
        rlverify_check.update("dqn", my_update, max_examples=50)

A failing check fails the test with the kit's report alone (the minimal input, expected against
got, the named bug), as a failed assertion reads, without rlverify's own frames and locals. The
methods take the options of :func:`rlverify.testing.check_equation` and
:func:`rlverify.testing.check_update` and return their reports.

The module lives at the top of the package, not in :mod:`rlverify.testing`, because pytest imports
every installed plugin when it starts: importing ``rlverify.testing`` loads Hypothesis and the
registry, which a test session that never asks for the fixture should not pay for. The kit, and
torch with it, is imported when a method is first called. ``pytest -p no:rlverify`` turns the
plugin off.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import pytest

if TYPE_CHECKING:
    from rlverify.testing import CheckReport, UpdateReport

__all__ = ["RlverifyCheck", "rlverify_check"]


class RlverifyCheck:
    """What the ``rlverify_check`` fixture returns: the kit's two checks, failing as assertions."""

    def equation(
        self, name: str, implementation: Callable[..., Any], **options: Any
    ) -> CheckReport:
        """:func:`rlverify.testing.check_equation`; on a mismatch the test fails with its report."""
        __tracebackhide__ = True
        from rlverify.testing import EquationMismatch, check_equation

        try:
            return check_equation(name, implementation, **options)
        except EquationMismatch as error:
            report = str(error)
        pytest.fail(report, pytrace=False)  # outside the except: no "during handling" chain

    def update(self, algorithm: str, step: Callable[..., Any], **options: Any) -> UpdateReport:
        """:func:`rlverify.testing.check_update`; on a mismatch the test fails with its report."""
        __tracebackhide__ = True
        from rlverify.testing import UpdateMismatch, check_update

        try:
            return check_update(algorithm, step, **options)
        except UpdateMismatch as error:
            report = str(error)
        pytest.fail(report, pytrace=False)


@pytest.fixture
def rlverify_check() -> RlverifyCheck:
    """Check a function against its equation, or a whole update step, inside a test:
    ``rlverify_check.equation(name, function, **options)`` and
    ``rlverify_check.update(algorithm, step, **options)``."""
    return RlverifyCheck()
