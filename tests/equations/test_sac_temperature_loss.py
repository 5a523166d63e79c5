"""Tests of SAC's temperature loss L(log α) = −1/N Σ log α (log π_i + H̄)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given

from rlverify.registry import Case
from rlverify.testing.strategies import sac_temperature_cases
from tests.helpers import (
    TORCH_DTYPES,
    Implementation,
    assert_bad_arguments_are_named,
    assert_cross_check,
    assert_within_tolerance,
    implementations,
    needs_torch,
)

NAME = "sac_temperature_loss"
verifies = pytest.mark.verifies(NAME)


@verifies
@pytest.mark.parametrize("dtype", TORCH_DTYPES)
def test_torch_matches_reference(dtype: str) -> None:
    """The torch implementation agrees with the NumPy reference on every drawn case, and its
    gradient in log α is −mean(log π + H̄) (the record's contract)."""
    assert_cross_check(NAME, dtype)  # type: ignore[arg-type]


@verifies
@pytest.mark.parametrize("sac_temperature_loss", implementations(NAME))
@given(case=sac_temperature_cases())
def test_the_loss_is_minus_log_alpha_times_the_mean_entropy_gap(
    sac_temperature_loss: Implementation, case: Case
) -> None:
    """L = −log α · mean_i(log π_i + H̄): exactly 0 at log α = 0 (α = 1), and linear in log α.

    The loss is written in log α, the parameter stepped. CleanRL's α-form −α(…) is −mean(…) at
    log α = 0, not 0; a flipped sign, log π − H̄ or a sum over the batch change the slope.
    """
    (loss,) = sac_temperature_loss(case)
    (at_one,) = sac_temperature_loss({**case, "log_alpha": np.array(0.0)})
    assert at_one == 0.0
    gap = np.mean(case["log_prob"] + case["target_entropy"])
    expected = -float(case["log_alpha"]) * gap
    assert_within_tolerance(NAME, sac_temperature_loss, case, [expected], [loss])


@verifies
@needs_torch
@pytest.mark.parametrize("dtype", ["float32", "float64"])
@given(case=sac_temperature_cases())
def test_torch_moves_log_alpha_only(dtype: str, case: Case) -> None:
    """Backpropagating the loss gives log α the gradient −mean(log π + H̄), and nothing to the
    log-densities, even when they carry the actor's graph.

    log π is data for the temperature: a gradient through it would train the actor on the
    temperature's objective. A descent step then raises α while the entropy −log π is below H̄.
    """
    import torch

    from rlverify.torch import sac_temperature_loss

    kind = getattr(torch, dtype)
    log_alpha = torch.tensor(float(case["log_alpha"]), dtype=kind, requires_grad=True)
    actor_output = torch.tensor(case["log_prob"], dtype=kind, requires_grad=True)
    log_prob = actor_output * 1.0  # a log-density still attached to the graph that made it
    loss = sac_temperature_loss(log_alpha, log_prob, target_entropy=case["target_entropy"])
    loss.backward()
    assert actor_output.grad is None
    assert log_alpha.grad is not None
    gap = float(np.mean(case["log_prob"] + case["target_entropy"]))
    expected = [np.array(-gap)]
    assert_within_tolerance(NAME, ("torch", dtype), case, expected, [log_alpha.grad.numpy()])
    if gap > 0:  # the entropy is below its target: descent raises log α
        assert float(log_alpha.grad) < 0


@verifies
@needs_torch
def test_the_kit_names_a_temperature_loss_that_lets_gradient_into_log_prob() -> None:
    """A loss that does not detach log π is named: ``gradient_into_target`` (a hazard where log π
    comes from under no_grad, as in CleanRL: a warning by default, a failure with
    ``hazards="fail"``)."""
    import torch

    from rlverify.testing import EquationMismatch, check_equation

    def leaky(
        log_alpha: torch.Tensor, log_prob: torch.Tensor, *, target_entropy: float
    ) -> torch.Tensor:
        return -(log_alpha * (log_prob + target_entropy)).mean()

    with pytest.raises(EquationMismatch) as caught:
        check_equation(NAME, leaky, max_examples=10, hazards="fail", shrink=False)
    assert caught.value.bugs == ("gradient_into_target",)
    report = check_equation(NAME, leaky, max_examples=10)
    assert [warning.bug for warning in report.warnings] == ["gradient_into_target"]


@verifies
@pytest.mark.parametrize("sac_temperature_loss", implementations(NAME))
@given(case=sac_temperature_cases())
def test_every_bad_argument_is_named(sac_temperature_loss: Implementation, case: Case) -> None:
    """A log_alpha that is not 0-d, a log_prob that is not [B] (a [B, 1] column), values that are
    not finite (reference) or not tensors (torch), and an empty batch are refused naming the
    argument."""
    assert_bad_arguments_are_named(
        NAME, sac_temperature_loss, case, batch=("log_prob",), empty="log_prob"
    )


@verifies
@pytest.mark.parametrize("sac_temperature_loss", implementations(NAME))
@given(case=sac_temperature_cases())
def test_rejects_a_target_entropy_that_is_not_a_finite_number(
    sac_temperature_loss: Implementation, case: Case
) -> None:
    """H̄ must be a finite real number; the error names target_entropy and the value."""
    for value, pattern in [
        (math.inf, r"^target_entropy must be finite, got inf$"),
        (math.nan, r"^target_entropy must be finite, got nan$"),
        (True, r"^target_entropy must be a finite real number, got True$"),
    ]:
        with pytest.raises(ValueError, match=pattern):
            sac_temperature_loss({**case, "target_entropy": value})


@verifies
@needs_torch
def test_torch_checks_without_reading_values() -> None:
    """On meta tensors (no values) the loss is a 0-d tensor: nothing waits for the device."""
    from rlverify.torch import sac_temperature_loss
    from tests.helpers import meta_tensor

    loss = sac_temperature_loss(meta_tensor(()), meta_tensor((7,)), target_entropy=-2.0)
    assert loss.shape == () and loss.device.type == "meta"
