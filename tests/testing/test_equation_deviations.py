"""What check_equation names when none of an equation's own bug formulas fits (issue 22, item 3):
the reference's result scaled by 2 or ½, negated, or clamped to a bound."""

from __future__ import annotations

from typing import Any

import pytest

torch = pytest.importorskip("torch")

from rlverify import torch as rt  # noqa: E402
from rlverify.testing import EquationMismatch, check_equation  # noqa: E402

pytestmark = pytest.mark.needs_torch


def target_doubled(reward: Any, next_q_values: Any, terminated: Any, *, gamma: float) -> Any:
    return 2.0 * rt.dqn_td_target(reward, next_q_values, terminated, gamma=gamma)


def target_negated(reward: Any, next_q_values: Any, terminated: Any, *, gamma: float) -> Any:
    return -rt.dqn_td_target(reward, next_q_values, terminated, gamma=gamma)


def target_clamped(reward: Any, next_q_values: Any, terminated: Any, *, gamma: float) -> Any:
    return rt.dqn_td_target(reward, next_q_values, terminated, gamma=gamma).clamp(-1.0, 1.0)


def target_unmasked_and_doubled(
    reward: Any, next_q_values: Any, terminated: Any, *, gamma: float
) -> Any:
    return 2.0 * (reward + gamma * next_q_values.max(dim=1).values)


@pytest.mark.parametrize(
    ("implementation", "bug", "evidence"),
    [
        (target_doubled, "result_doubled", "exactly 2× the reference's"),
        (target_negated, "result_sign_flipped", "exactly the negative of the reference's"),
        (target_clamped, "result_clamped", "sit on ±1"),
    ],
    ids=["doubled", "negated", "clamped"],
)
def test_a_scaled_negated_or_clamped_result_is_named(
    implementation: Any, bug: str, evidence: str
) -> None:
    with pytest.raises(EquationMismatch) as caught:
        check_equation("dqn_td_target", implementation, max_examples=50, shrink=False)
    error = caught.value
    assert error.bugs == (bug,), str(error)
    assert evidence in error.diagnosis[0].evidence


def test_a_bug_formula_and_a_scaling_together_are_both_named_in_order() -> None:
    with pytest.raises(EquationMismatch) as caught:
        check_equation("dqn_td_target", target_unmasked_and_doubled, max_examples=50, shrink=False)
    error = caught.value
    assert error.bugs == ("no_terminal_mask", "result_doubled"), str(error)
    assert "what the [no_terminal_mask] formula gives" in error.diagnosis[1].evidence
