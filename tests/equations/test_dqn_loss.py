"""Tests of the DQN loss L = 1/N Σ (Q(s_i, a_i; θ) − y_i)²."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from rlverify import reference
from rlverify.registry import Case
from rlverify.testing.strategies import dqn_loss_cases, floats
from tests.helpers import (
    TORCH_DTYPES,
    Implementation,
    assert_bad_arguments_are_named,
    assert_cross_check,
    assert_untaken_actions_do_not_matter,
    assert_zero_exactly_on_target,
    close,
    implementations,
    meta_tensor,
    needs_torch,
    taken_values,
)

NAME = "dqn_loss"
verifies = pytest.mark.verifies(NAME)


@verifies
@pytest.mark.parametrize("dtype", TORCH_DTYPES)
def test_torch_matches_reference(dtype: str) -> None:
    """The torch implementation agrees with the NumPy reference on every drawn case, within
    B + 4 ulps of the largest square."""
    assert_cross_check(NAME, dtype)  # type: ignore[arg-type]


@verifies
@pytest.mark.parametrize("dqn_loss", implementations(NAME))
@given(case=dqn_loss_cases())
def test_zero_exactly_when_predictions_hit_the_targets(
    dqn_loss: Implementation, case: Case
) -> None:
    """The loss is zero when Q(s_i, a_i) = y_i for every i, and positive otherwise.

    A mean of squares is zero iff every square is, i.e. iff every TD error is zero.
    """
    assert_zero_exactly_on_target(NAME, dqn_loss, case)


@verifies
@pytest.mark.parametrize("dqn_loss", implementations(NAME))
@given(case=dqn_loss_cases(), data=st.data())
def test_actions_not_taken_do_not_matter(
    dqn_loss: Implementation, case: Case, data: st.DataObject
) -> None:
    """Changing the value of an action that was not taken leaves the loss unchanged.

    Only Q(s_i, a_i) enters the sum.
    """
    assert_untaken_actions_do_not_matter(NAME, dqn_loss, case, data.draw(floats(-100.0, 100.0)))


@verifies
@pytest.mark.parametrize("dqn_loss", implementations(NAME))
@given(case=dqn_loss_cases())
def test_is_a_mean_not_a_sum(dqn_loss: Implementation, case: Case) -> None:
    """Repeating the batch twice leaves the loss unchanged: it is a mean over transitions.

    1/(2N) Σ over two copies = 1/N Σ over one; a sum would double.
    """
    twice = {key: np.concatenate([value, value]) for key, value in case.items()}
    (loss,) = dqn_loss(case)
    (loss_twice,) = dqn_loss(twice)
    scale = (np.abs(case["q_values"]).max() + np.abs(case["target"]).max()) ** 2
    assert close(loss, loss_twice, dqn_loss.dtype, scale, ulps=4 * len(case["target"]) + 8)


@verifies
@pytest.mark.parametrize("dqn_loss", implementations(NAME))
def test_worked_example(dqn_loss: Implementation) -> None:
    """Q(s, a) = [1, 5], y = [3, 4]: L = ((1 − 3)² + (5 − 4)²) / 2 = 2.5 — the squared *difference*,
    not Q − y² as the handout prints it (which would give ((1 − 9) + (5 − 16)) / 2 = −9.5)."""
    case: Case = {
        "q_values": np.array([[1.0, 7.0], [0.0, 5.0]]),
        "action": np.array([0, 1]),
        "target": np.array([3.0, 4.0]),
    }
    (loss,) = dqn_loss(case)
    assert loss == 2.5


@verifies
@needs_torch
@given(case=dqn_loss_cases())
def test_gradient_is_two_over_n_times_the_td_error_on_taken_actions(case: Case) -> None:
    """∂L/∂Q(s_i, a) = 2/N (Q(s_i, a_i) − y_i) for a = a_i and 0 for every other action.

    Differentiate the mean of squares term by term; the other actions do not appear in L.
    """
    import torch

    from rlverify.torch import dqn_loss

    q = torch.tensor(case["q_values"], requires_grad=True)
    loss = dqn_loss(q, torch.tensor(case["action"]), torch.tensor(case["target"]))
    loss.backward()
    B = q.shape[0]
    expected = np.zeros_like(case["q_values"])
    expected[np.arange(B), case["action"]] = 2.0 / B * (taken_values(case) - case["target"])
    assert q.grad is not None
    np.testing.assert_allclose(q.grad.numpy(), expected, rtol=1e-12, atol=1e-12)


@verifies
@given(case=dqn_loss_cases(), data=st.data())
def test_reference_has_the_same_gradient_by_central_differences(
    case: Case, data: st.DataObject
) -> None:
    """The reference's slope along Q(s_i, a_i) is 2/N (Q(s_i, a_i) − y_i).

    The loss is quadratic in each Q, so a central difference is exact up to rounding.
    """
    B = len(case["target"])
    i = data.draw(st.integers(0, B - 1))
    h = 1e-3
    up, down = case["q_values"].copy(), case["q_values"].copy()
    up[i, case["action"][i]] += h
    down[i, case["action"][i]] -= h
    slope = (
        reference.dqn_loss(up, case["action"], case["target"])
        - reference.dqn_loss(down, case["action"], case["target"])
    ) / (2 * h)
    # The loss values (up to about 200²) round at 1e-11; divided by 2h that is well under 1e-6.
    assert abs(slope - 2.0 / B * (taken_values(case)[i] - case["target"][i])) < 1e-6


@verifies
@needs_torch
def test_torch_lets_no_gradient_into_the_target() -> None:
    """No gradient reaches the target, even one computed from a tensor that requires it.

    y is a regression target: the semi-gradient of Q-learning treats it as a constant.
    """
    import torch

    from rlverify.torch import dqn_loss

    q = torch.randn(4, 3, requires_grad=True)
    source = torch.randn(4, requires_grad=True)
    dqn_loss(q, torch.tensor([0, 1, 2, 0]), source * 3).backward()
    assert source.grad is None
    assert q.grad is not None


@verifies
@pytest.mark.parametrize("dqn_loss", implementations(NAME))
@pytest.mark.parametrize(
    ("action", "error", "pattern"),
    [
        (
            np.array([0, 3]),
            IndexError,
            r"action holds 3, outside the 3 actions of q_values \(valid: 0\.\.2\)",
        ),
        (np.array([-1, 0]), IndexError, r"action holds -1"),
        (np.array([0.0, 1.0]), ValueError, r"action must (hold|be an) integer"),
        (np.array([[0], [1]]), ValueError, r"action must have 1 dimension"),
        (np.array([0, 1, 2]), ValueError, r"batch sizes differ"),
    ],
)
def test_rejects_bad_actions(
    dqn_loss: Implementation, action: np.ndarray, error: type[Exception], pattern: str
) -> None:
    """Actions outside [0, A), non-integer actions and mis-shaped actions are refused, naming
    ``action`` and the value."""
    case: Case = {"q_values": np.zeros((2, 3)), "action": action, "target": np.zeros(2)}
    with pytest.raises(error, match=pattern):
        dqn_loss(case)


@verifies
@pytest.mark.parametrize("dqn_loss", implementations(NAME))
def test_rejects_a_column_target(dqn_loss: Implementation) -> None:
    """A [B, 1] target is refused: Q(s, a) [B] − y [B, 1] would broadcast to a [B, B] matrix."""
    case: Case = {
        "q_values": np.zeros((2, 3)),
        "action": np.array([0, 1]),
        "target": np.zeros((2, 1)),
    }
    with pytest.raises(ValueError, match=r"target must have 1 dimension.*\(2, 1\)"):
        dqn_loss(case)


@verifies
@pytest.mark.parametrize("dqn_loss", implementations(NAME))
def test_rejects_an_empty_batch(dqn_loss: Implementation) -> None:
    """The mean over zero transitions is undefined: an empty batch is refused."""
    case: Case = {
        "q_values": np.zeros((0, 3)),
        "action": np.zeros(0, dtype=np.int64),
        "target": np.zeros(0),
    }
    with pytest.raises(ValueError, match="empty batch"):
        dqn_loss(case)


@verifies
@pytest.mark.parametrize("dqn_loss", implementations(NAME))
@given(case=dqn_loss_cases())
def test_every_bad_argument_is_named(dqn_loss: Implementation, case: Case) -> None:
    """Any argument of the wrong rank, of the wrong batch length, not finite (reference) or not a
    tensor (torch) is refused with an error that names that argument."""
    assert_bad_arguments_are_named(
        NAME, dqn_loss, case, batch=("q_values", "action", "target"), empty="q_values"
    )


@verifies
def test_reference_rejects_values_that_are_not_numbers() -> None:
    """Ragged nested lists and strings are not Q-values: the reference names the argument."""
    with pytest.raises(ValueError, match=r"^q_values must be an array of numbers"):
        reference.dqn_loss([[1.0, 2.0], [3.0]], [0, 0], [0.0, 0.0])
    with pytest.raises(ValueError, match=r"^target must hold real numbers, got dtype <U1"):
        reference.dqn_loss([[1.0]], [0], ["a"])
    with pytest.raises(ValueError, match=r"^target must hold real numbers, got dtype bool"):
        reference.dqn_loss([[1.0]], [0], [True])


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
    a = np.array([0, 1])
    y = np.array([-scale, 1.0])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        got_reference = reference.dqn_loss(q, a, y)
        got_torch = rlt.dqn_loss(torch.tensor(q), torch.tensor(a), torch.tensor(y))
    assert got_reference == float(got_torch)
    assert got_reference == float("inf")


@verifies
@needs_torch
def test_tensors_on_different_devices_are_named() -> None:
    """The meta device stands in for an accelerator: the error names each argument's device,
    where torch's own says only 'Tensor on device meta is not on the expected device cpu'."""
    import torch

    from rlverify import torch as rlt

    B, A = 3, 2
    with pytest.raises(ValueError, match=r"^tensors on different devices: ") as error:
        rlt.dqn_loss(meta_tensor((B, A)), torch.zeros(B, dtype=torch.long), torch.zeros(B))
    assert "q_values on meta, action on cpu, target on cpu" in str(error.value)


@verifies
@needs_torch
def test_indices_on_an_accelerator_are_not_read_back_to_check_their_range() -> None:
    """Index ranges are checked only on CPU tensors; on an accelerator (meta stands in) reading
    them back would synchronise, so the call goes through without it and gives a result on the
    device (meta tensors hold no values: any read of one raises)."""
    import torch

    from rlverify import torch as rlt

    B, A = 3, 2
    action = torch.zeros(B, dtype=torch.long, device="meta")
    loss = rlt.dqn_loss(meta_tensor((B, A)), action, meta_tensor((B,)))
    assert loss.device.type == "meta" and loss.shape == ()
