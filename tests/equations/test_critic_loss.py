"""Tests of the DDPG critic loss L = 1/N Σ (Q(s_i, a_i) − y_i)²."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given

from rlverify.testing.strategies import Case, critic_loss_cases
from tests.helpers import (
    BACKENDS,
    TORCH_DTYPES,
    assert_bad_arguments_are_named,
    assert_cross_check,
    close,
    needs_torch,
    run,
)

NAME = "critic_loss"
verifies = pytest.mark.verifies(NAME)


@verifies
@pytest.mark.parametrize("dtype", TORCH_DTYPES)
def test_torch_matches_reference(dtype: str) -> None:
    """The torch implementation agrees with the NumPy reference, within B + 4 ulps of the largest
    square."""
    assert_cross_check(NAME, dtype)  # type: ignore[arg-type]


@verifies
@pytest.mark.parametrize("backend", BACKENDS)
@given(case=critic_loss_cases())
def test_zero_exactly_when_predictions_hit_the_targets(
    backend: tuple[str, str], case: Case
) -> None:
    """The loss is zero when Q = y, and positive when any prediction misses.

    A mean of squares vanishes iff every square does.
    """
    (on_target,) = run(NAME, backend, {**case, "target": case["q_values"]})
    assert on_target == 0.0
    (loss,) = run(NAME, backend, case)
    errors = np.abs(case["q_values"] - case["target"])
    if np.max(errors) > 1e-15:
        assert loss > 0.0


@verifies
@pytest.mark.parametrize("backend", BACKENDS)
@given(case=critic_loss_cases())
def test_symmetric_and_a_mean(backend: tuple[str, str], case: Case) -> None:
    """Swapping predictions and targets, or repeating the batch, leaves the loss unchanged.

    (Q − y)² = (y − Q)², and a mean over two copies of a batch is the mean over one (a sum, or a
    factor ½, would show here).
    """
    (loss,) = run(NAME, backend, case)
    (swapped,) = run(NAME, backend, {"q_values": case["target"], "target": case["q_values"]})
    twice = {key: np.concatenate([value, value]) for key, value in case.items()}
    (repeated,) = run(NAME, backend, twice)
    scale = (np.abs(case["q_values"]).max() + np.abs(case["target"]).max()) ** 2
    assert loss == swapped
    assert close(loss, repeated, backend[1], scale, ulps=4 * len(case["target"]) + 8)


@verifies
@pytest.mark.parametrize("backend", BACKENDS)
def test_worked_example(backend: tuple[str, str]) -> None:
    """Q = [1, 5], y = [3, 4]: L = (4 + 1)/2 = 2.5, the mean squared difference. The handout's
    printed form, Q − y², would give ((1 − 9) + (5 − 16))/2 = −9.5: a negative "squared error"."""
    (loss,) = run(NAME, backend, {"q_values": np.array([1.0, 5.0]), "target": np.array([3.0, 4.0])})
    assert loss == 2.5


@verifies
@needs_torch
@given(case=critic_loss_cases())
def test_gradient_is_two_over_n_times_the_td_error(case: Case) -> None:
    """∂L/∂Q_i = 2/N (Q_i − y_i), and no gradient flows into y.

    The target is a constant of the regression: only the critic's prediction is pulled toward it.
    """
    import torch

    from rlverify.torch import critic_loss

    q = torch.tensor(case["q_values"], requires_grad=True)
    y = torch.tensor(case["target"], requires_grad=True)
    critic_loss(q, y * 1.0).backward()
    B = len(case["target"])
    assert q.grad is not None
    np.testing.assert_allclose(
        q.grad.numpy(), 2.0 / B * (case["q_values"] - case["target"]), rtol=1e-12, atol=1e-12
    )
    assert y.grad is None


@verifies
@pytest.mark.parametrize("backend", BACKENDS)
def test_rejects_a_column_of_predictions(backend: tuple[str, str]) -> None:
    """A [B, 1] critic output against a [B] target is refused: their difference would broadcast to
    [B, B] and the loss would average B² wrong terms."""
    with pytest.raises(ValueError, match=r"q_values must have 1 dimension.*\(4, 1\)"):
        run(NAME, backend, {"q_values": np.zeros((4, 1)), "target": np.zeros(4)})


@verifies
@pytest.mark.parametrize("backend", BACKENDS)
def test_rejects_batches_of_different_sizes_and_empty_batches(backend: tuple[str, str]) -> None:
    """Predictions and targets must pair up one to one, and there must be at least one."""
    with pytest.raises(ValueError, match=r"batch sizes differ: q_values \(3,\), target \(2,\)"):
        run(NAME, backend, {"q_values": np.zeros(3), "target": np.zeros(2)})
    with pytest.raises(ValueError, match="empty batch"):
        run(NAME, backend, {"q_values": np.zeros(0), "target": np.zeros(0)})


@verifies
@pytest.mark.parametrize("backend", BACKENDS)
@given(case=critic_loss_cases())
def test_every_bad_argument_is_named(backend: tuple[str, str], case: Case) -> None:
    """Any argument of the wrong rank, of the wrong batch length, not finite (reference) or not a
    tensor (torch) is refused with an error that names that argument."""
    assert_bad_arguments_are_named(
        NAME, backend, case, batch=("q_values", "target"), empty="q_values"
    )
