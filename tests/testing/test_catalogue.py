"""The catalogue of buggy implementations: every bug is caught, and diagnosed as the bug it is."""

from __future__ import annotations

import pytest

pytest.importorskip("torch")

from rlverify.equations import equation_names
from rlverify.testing import EquationMismatch, check_equation
from tests.testing.catalogue import CATALOGUE, Bug

pytestmark = pytest.mark.needs_torch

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
}


def test_the_catalogue_covers_every_equation_and_every_named_bug_class() -> None:
    """At least 20 bugs, every equation of the registry, every bug class the issue names."""
    assert len(CATALOGUE) >= 20
    assert {bug.equation for bug in CATALOGUE} == set(equation_names())
    named = {b for bug in CATALOGUE for b in (bug.bug, *bug.also)}
    assert named >= ISSUE_BUG_CLASSES
    assert {bug.backend for bug in CATALOGUE} == {"torch", "numpy"}


@pytest.mark.slow
@pytest.mark.parametrize("bug", CATALOGUE, ids=lambda bug: bug.id)
def test_every_bug_is_caught_and_named(bug: Bug) -> None:
    """The kit raises EquationMismatch and names the planted bug, and nothing else: a wrong name
    sends the user after a bug that is not there."""
    with pytest.raises(EquationMismatch) as caught:
        check_equation(
            bug.equation,
            bug.implementation,
            backend=bug.backend,  # type: ignore[arg-type]
            max_examples=FAST_EXAMPLES,
        )
    mismatch = caught.value
    assert mismatch.bugs == (bug.bug, *bug.also), mismatch.report()
    report = str(mismatch)
    assert f"[{bug.bug}]" in report
    assert bug.equation in report
    assert "Minimal failing input" in report
