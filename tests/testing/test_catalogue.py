"""The catalogue of buggy implementations: every bug is caught, and diagnosed as the bug it is."""

from __future__ import annotations

import pytest
from hypothesis import settings

pytest.importorskip("torch")

from rlverify.registry import EQUATIONS, equation_names
from rlverify.testing import EquationMismatch, check_equation
from tests.testing.catalogue import CATALOGUE, Bug

# A catalogue: every catalogued buggy implementation, both backends (nox -s slow).
pytestmark = [pytest.mark.needs_torch, pytest.mark.slow]

FAST_EXAMPLES = 50
"""Examples per dtype: the bugs are found within a few dozen (the median within the first few)."""

ISSUE_BUG_CLASSES = {
    "no_terminal_mask",  # bootstrapping through terminal states
    "inverted_terminal_mask",
    "max_wrong_axis",
    "min_instead_of_max",
    "mean_instead_of_max",
    "discounted_reward",
    "sum_instead_of_mean",
    "half_scaled",
    "gradient_into_target",
    "broadcast",  # [B, 1] vs [B]
    "tau_swapped",
    "updates_online",
    "sign_flipped",
    "ignored_alpha",
    "simultaneous_update",
    "wrong_action",  # the DDPG target using a wrong action
    "selects_with_target_network",  # Double DQN selecting with the wrong network
    "evaluates_with_online_network",  # ... or evaluating with it
    # the five shipped bugs the kit used to leave unnamed
    "argmax_as_max",
    "max_instead_of_taken",
    "target_mixed_with_itself",
    "mask_added_not_multiplied",
    "tau_not_the_argument",
}


def test_the_catalogue_covers_every_equation_and_every_named_bug_class() -> None:
    """At least 20 bugs, every equation of the handout (and only registered ones), every bug class
    the issue names. That the kit names every registered bug hypothesis, for every equation, is
    derived from the registry: tests/testing/test_hypotheses.py plants each one."""
    assert len(CATALOGUE) >= 20
    handout = {equation.name for equation in EQUATIONS if equation.section is not None}
    assert handout <= {bug.equation for bug in CATALOGUE} <= set(equation_names())
    named = {b for bug in CATALOGUE for b in (bug.bug, *bug.also)}
    assert named >= ISSUE_BUG_CLASSES
    assert {bug.backend for bug in CATALOGUE} == {"torch", "numpy"}


THOROUGH = settings.default is not None and settings.default.max_examples >= 200
"""Under HYPOTHESIS_PROFILE=thorough every bug is also shrunk; the fast tier shrinks one per
equation (shrinking is most of the time of a failing check, and the diagnosis does not depend on it)."""
SHRUNK = {
    bug.id
    for bug in CATALOGUE
    if THOROUGH or bug is next(b for b in CATALOGUE if b.equation == bug.equation)
}


@pytest.mark.parametrize("bug", CATALOGUE, ids=lambda bug: bug.id)
def test_every_bug_is_caught_and_named(bug: Bug) -> None:
    """The kit raises EquationMismatch and names the planted bug, and nothing else: a wrong name
    sends the user after a bug that is not there."""
    _assert_caught(bug, shrink=False)


@pytest.mark.slow
@pytest.mark.parametrize("bug", [b for b in CATALOGUE if b.id in SHRUNK], ids=lambda bug: bug.id)
def test_every_bug_is_named_on_its_minimal_input(bug: Bug) -> None:
    """The same after shrinking: a degenerate minimal input must not lead the diagnosis astray."""
    _assert_caught(bug, shrink=True)


def _assert_caught(bug: Bug, *, shrink: bool) -> None:
    with pytest.raises(EquationMismatch) as caught:
        check_equation(
            bug.equation,
            bug.implementation,
            backend=bug.backend,  # type: ignore[arg-type]
            max_examples=FAST_EXAMPLES,
            shrink=shrink,
            hazards=bug.hazards,  # type: ignore[arg-type]
        )
    mismatch = caught.value
    assert mismatch.bugs == (bug.bug, *bug.also), mismatch.report()
    report = str(mismatch)
    assert f"[{bug.bug}]" in report
    assert bug.equation in report
    assert "Minimal failing input" in report
