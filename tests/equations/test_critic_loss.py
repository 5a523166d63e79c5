"""Tests of the DDPG critic loss L = 1/N Σ (Q(s_i, a_i) − y_i)²."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given

from rlverify.registry import Case
from rlverify.testing.strategies import critic_loss_cases
from tests.helpers import (
    TORCH_DTYPES,
    Implementation,
    assert_bad_arguments_are_named,
    assert_cross_check,
    close,
    implementations,
    meta_tensor,
    needs_torch,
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
@pytest.mark.parametrize("critic_loss", implementations(NAME))
@given(case=critic_loss_cases())
def test_zero_exactly_when_predictions_hit_the_targets(
    critic_loss: Implementation, case: Case
) -> None:
    """The loss is zero when Q = y, and positive when any prediction misses.

    A mean of squares vanishes iff every square does.
    """
    (on_target,) = critic_loss({**case, "target": case["q_values"]})
    assert on_target == 0.0
    (loss,) = critic_loss(case)
    errors = np.abs(case["q_values"] - case["target"])
    if np.max(errors) > 1e-15:
        assert loss > 0.0


@verifies
@pytest.mark.parametrize("critic_loss", implementations(NAME))
@given(case=critic_loss_cases())
def test_symmetric_and_a_mean(critic_loss: Implementation, case: Case) -> None:
    """Swapping predictions and targets, or repeating the batch, leaves the loss unchanged.

    (Q − y)² = (y − Q)², and a mean over two copies of a batch is the mean over one (a sum, or a
    factor ½, would show here).
    """
    (loss,) = critic_loss(case)
    (swapped,) = critic_loss({"q_values": case["target"], "target": case["q_values"]})
    twice = {key: np.concatenate([value, value]) for key, value in case.items()}
    (repeated,) = critic_loss(twice)
    scale = (np.abs(case["q_values"]).max() + np.abs(case["target"]).max()) ** 2
    assert loss == swapped
    assert close(loss, repeated, critic_loss.dtype, scale, ulps=4 * len(case["target"]) + 8)


@verifies
@pytest.mark.parametrize("critic_loss", implementations(NAME))
def test_worked_example(critic_loss: Implementation) -> None:
    """Q = [1, 5], y = [3, 4]: L = (4 + 1)/2 = 2.5, the mean squared difference. The handout's
    printed form, Q − y², would give ((1 − 9) + (5 − 16))/2 = −9.5: a negative "squared error"."""
    (loss,) = critic_loss({"q_values": np.array([1.0, 5.0]), "target": np.array([3.0, 4.0])})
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
@pytest.mark.parametrize("critic_loss", implementations(NAME))
def test_rejects_a_column_of_predictions(critic_loss: Implementation) -> None:
    """A [B, 1] critic output against a [B] target is refused: their difference would broadcast to
    [B, B] and the loss would average B² wrong terms."""
    with pytest.raises(ValueError, match=r"q_values must have 1 dimension.*\(4, 1\)"):
        critic_loss({"q_values": np.zeros((4, 1)), "target": np.zeros(4)})


@verifies
@pytest.mark.parametrize("critic_loss", implementations(NAME))
def test_rejects_batches_of_different_sizes_and_empty_batches(critic_loss: Implementation) -> None:
    """Predictions and targets must pair up one to one, and there must be at least one."""
    with pytest.raises(ValueError, match=r"batch sizes differ: q_values \(3,\), target \(2,\)"):
        critic_loss({"q_values": np.zeros(3), "target": np.zeros(2)})
    with pytest.raises(ValueError, match="empty batch"):
        critic_loss({"q_values": np.zeros(0), "target": np.zeros(0)})


@verifies
@pytest.mark.parametrize("critic_loss", implementations(NAME))
@given(case=critic_loss_cases())
def test_every_bad_argument_is_named(critic_loss: Implementation, case: Case) -> None:
    """Any argument of the wrong rank, of the wrong batch length, not finite (reference) or not a
    tensor (torch) is refused with an error that names that argument."""
    assert_bad_arguments_are_named(
        NAME, critic_loss, case, batch=("q_values", "target"), empty="q_values"
    )


# --- edge cases (moved from tests/test_equation_edge_cases.py) ----------------------------------


@verifies
@needs_torch
@pytest.mark.parametrize("scale", [1e200, 1e308])
def test_a_loss_beyond_float64_is_inf_in_both_backends(scale: float) -> None:
    """Finite inputs whose squared (or differenced) TD error exceeds float64's range: both
    backends return what IEEE arithmetic gives, what torch computes (inf for a squared error; the
    Huber loss is linear there, and finite until the difference itself overflows), with no
    OverflowError and no warning."""
    import warnings

    import torch

    from rlverify import reference
    from rlverify import torch as rlt

    q = np.array([[scale, 0.0], [0.0, 1.0]])
    y = np.array([-scale, 1.0])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        got_reference = reference.critic_loss(q[:, 0], y)
        got_torch = rlt.critic_loss(torch.tensor(q)[:, 0], torch.tensor(y))
    assert got_reference == float(got_torch)
    assert got_reference == float("inf")


@verifies
@needs_torch
def test_tensors_on_different_devices_are_named() -> None:
    """The meta device stands in for an accelerator: the error names each argument's device,
    where torch's own says only 'Tensor on device meta is not on the expected device cpu'."""
    import torch

    from rlverify import torch as rlt

    B = 3
    with pytest.raises(ValueError, match=r"^tensors on different devices: ") as error:
        rlt.critic_loss(torch.zeros(B), meta_tensor((B,)))
    assert "q_values on cpu, target on meta" in str(error.value)
