"""Tests of the DQN loss L = 1/N Σ (Q(s_i, a_i; θ) − y_i)²."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from rlverify import reference
from rlverify.testing.strategies import Case, dqn_loss_cases, floats
from tests.helpers import (
    BACKENDS,
    TORCH_DTYPES,
    assert_bad_arguments_are_named,
    assert_cross_check,
    assert_untaken_actions_do_not_matter,
    assert_zero_exactly_on_target,
    close,
    needs_torch,
    run,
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
@pytest.mark.parametrize("backend", BACKENDS)
@given(case=dqn_loss_cases())
def test_zero_exactly_when_predictions_hit_the_targets(
    backend: tuple[str, str], case: Case
) -> None:
    """The loss is zero when Q(s_i, a_i) = y_i for every i, and positive otherwise.

    A mean of squares is zero iff every square is, i.e. iff every TD error is zero.
    """
    assert_zero_exactly_on_target(NAME, backend, case)


@verifies
@pytest.mark.parametrize("backend", BACKENDS)
@given(case=dqn_loss_cases(), data=st.data())
def test_actions_not_taken_do_not_matter(
    backend: tuple[str, str], case: Case, data: st.DataObject
) -> None:
    """Changing the value of an action that was not taken leaves the loss unchanged.

    Only Q(s_i, a_i) enters the sum.
    """
    assert_untaken_actions_do_not_matter(NAME, backend, case, data.draw(floats(-100.0, 100.0)))


@verifies
@pytest.mark.parametrize("backend", BACKENDS)
@given(case=dqn_loss_cases())
def test_is_a_mean_not_a_sum(backend: tuple[str, str], case: Case) -> None:
    """Repeating the batch twice leaves the loss unchanged: it is a mean over transitions.

    1/(2N) Σ over two copies = 1/N Σ over one; a sum would double.
    """
    twice = {key: np.concatenate([value, value]) for key, value in case.items()}
    (loss,) = run(NAME, backend, case)
    (loss_twice,) = run(NAME, backend, twice)
    scale = (np.abs(case["q_values"]).max() + np.abs(case["target"]).max()) ** 2
    assert close(loss, loss_twice, backend[1], scale, ulps=4 * len(case["target"]) + 8)


@verifies
@pytest.mark.parametrize("backend", BACKENDS)
def test_worked_example(backend: tuple[str, str]) -> None:
    """Q(s, a) = [1, 5], y = [3, 4]: L = ((1 − 3)² + (5 − 4)²) / 2 = 2.5 — the squared *difference*,
    not Q − y² as the handout prints it (which would give ((1 − 9) + (5 − 16)) / 2 = −9.5)."""
    case: Case = {
        "q_values": np.array([[1.0, 7.0], [0.0, 5.0]]),
        "action": np.array([0, 1]),
        "target": np.array([3.0, 4.0]),
    }
    (loss,) = run(NAME, backend, case)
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
@pytest.mark.parametrize("backend", BACKENDS)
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
    backend: tuple[str, str], action: np.ndarray, error: type[Exception], pattern: str
) -> None:
    """Actions outside [0, A), non-integer actions and mis-shaped actions are refused, naming
    ``action`` and the value."""
    case: Case = {"q_values": np.zeros((2, 3)), "action": action, "target": np.zeros(2)}
    with pytest.raises(error, match=pattern):
        run(NAME, backend, case)


@verifies
@pytest.mark.parametrize("backend", BACKENDS)
def test_rejects_a_column_target(backend: tuple[str, str]) -> None:
    """A [B, 1] target is refused: Q(s, a) [B] − y [B, 1] would broadcast to a [B, B] matrix."""
    case: Case = {
        "q_values": np.zeros((2, 3)),
        "action": np.array([0, 1]),
        "target": np.zeros((2, 1)),
    }
    with pytest.raises(ValueError, match=r"target must have 1 dimension.*\(2, 1\)"):
        run(NAME, backend, case)


@verifies
@pytest.mark.parametrize("backend", BACKENDS)
def test_rejects_an_empty_batch(backend: tuple[str, str]) -> None:
    """The mean over zero transitions is undefined: an empty batch is refused."""
    case: Case = {
        "q_values": np.zeros((0, 3)),
        "action": np.zeros(0, dtype=np.int64),
        "target": np.zeros(0),
    }
    with pytest.raises(ValueError, match="empty batch"):
        run(NAME, backend, case)


@verifies
@pytest.mark.parametrize("backend", BACKENDS)
@given(case=dqn_loss_cases())
def test_every_bad_argument_is_named(backend: tuple[str, str], case: Case) -> None:
    """Any argument of the wrong rank, of the wrong batch length, not finite (reference) or not a
    tensor (torch) is refused with an error that names that argument."""
    assert_bad_arguments_are_named(
        NAME, backend, case, batch=("q_values", "action", "target"), empty="q_values"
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
