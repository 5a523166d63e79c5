"""Tests of the Huber TD loss L = 1/N Σ h_δ(Q(s_i, a_i; θ) − y_i)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from rlverify import reference
from rlverify.testing.strategies import Case, floats, huber_loss_cases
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

NAME = "huber_td_loss"
verifies = pytest.mark.verifies(NAME)


def _errors(case: Case) -> np.ndarray:
    """The TD errors x_i = Q(s_i, a_i) − y_i."""
    errors: np.ndarray = taken_values(case) - case["target"]
    return errors


def _scale(case: Case) -> float:
    return float(np.abs(case["q_values"]).max() + np.abs(case["target"]).max()) ** 2 + 1.0


@verifies
@pytest.mark.parametrize("dtype", TORCH_DTYPES)
def test_torch_matches_reference(dtype: str) -> None:
    """The torch implementation agrees with the NumPy reference on every drawn case, within
    B + 4 ulps of min(δ, s)·s."""
    assert_cross_check(NAME, dtype)  # type: ignore[arg-type]


@verifies
@pytest.mark.parametrize("backend", BACKENDS)
@given(case=huber_loss_cases())
def test_is_half_the_squared_error_while_every_error_is_within_delta(
    backend: tuple[str, str], case: Case
) -> None:
    """With δ at least every |x_i|, the loss is half the mean squared TD error, ½·dqn_loss.

    Every error then falls on the quadratic branch, h_δ(x) = ½x².
    """
    delta = float(np.abs(_errors(case)).max()) + 1.0
    (loss,) = run(NAME, backend, {**case, "delta": delta})
    half_mse = 0.5 * float(np.mean(_errors(case) ** 2))
    assert close(loss, half_mse, backend[1], _scale(case), ulps=4 * len(case["target"]) + 8)


@verifies
@pytest.mark.parametrize("backend", BACKENDS)
@given(case=huber_loss_cases())
def test_is_linear_in_the_errors_beyond_delta(backend: tuple[str, str], case: Case) -> None:
    """With every |x_i| > δ, the loss is δ(mean |x_i| − ½δ).

    Every error then falls on the linear branch, h_δ(x) = δ(|x| − ½δ).
    """
    smallest = float(np.abs(_errors(case)).min())
    if smallest < 1e-6:
        return  # an error of 0 lies within every δ > 0 (and a tiny δ underflows in float32)
    delta = smallest / 2
    (loss,) = run(NAME, backend, {**case, "delta": delta})
    expected = delta * (float(np.mean(np.abs(_errors(case)))) - 0.5 * delta)
    assert close(loss, expected, backend[1], _scale(case), ulps=4 * len(case["target"]) + 8)


@verifies
@pytest.mark.parametrize("backend", BACKENDS)
@given(case=huber_loss_cases())
def test_lies_below_both_the_square_and_the_absolute_error(
    backend: tuple[str, str], case: Case
) -> None:
    """0 ≤ L ≤ ½ mean x² and L ≤ δ mean |x|.

    ½x² − h_δ(x) = ½(|x| − δ)² ≥ 0 beyond δ, and δ|x| − h_δ(x) is δ|x| − ½x² ≥ 0 within δ or ½δ²
    beyond it: the Huber loss is the smaller of the two shapes it joins.
    """
    (loss,) = run(NAME, backend, case)
    x = _errors(case)
    slack = 8 * len(x) * np.finfo(np.float32 if backend[1] == "float32" else np.float64).eps
    tolerance = slack * _scale(case)
    assert -tolerance <= loss <= 0.5 * float(np.mean(x**2)) + tolerance
    assert loss <= case["delta"] * float(np.mean(np.abs(x))) + tolerance


@verifies
@pytest.mark.parametrize("backend", BACKENDS)
@given(case=huber_loss_cases())
def test_scaling_errors_and_delta_by_two_scales_the_loss_by_four(
    backend: tuple[str, str], case: Case
) -> None:
    """L(2Q, 2y; 2δ) = 4 L(Q, y; δ).

    h_{kδ}(kx) = k² h_δ(x) on both branches: ½(kx)² = k²·½x² and kδ(k|x| − ½kδ) = k²·δ(|x| − ½δ).
    Doubling is exact in floating point, so only an underflowing square can make the two differ.
    A loss that ignores δ, or smooth_l1_loss(beta=δ) (h_δ/δ), scales differently.
    """
    doubled = {**case, "q_values": 2 * case["q_values"], "target": 2 * case["target"]}
    (loss,) = run(NAME, backend, case)
    (loss_doubled,) = run(NAME, backend, {**doubled, "delta": 2 * case["delta"]})
    assert close(loss_doubled, 4 * loss, backend[1], _scale(case), ulps=1)


@verifies
@pytest.mark.parametrize("backend", BACKENDS)
@given(case=huber_loss_cases())
def test_zero_exactly_when_predictions_hit_the_targets(
    backend: tuple[str, str], case: Case
) -> None:
    """The loss is zero when Q(s_i, a_i) = y_i for every i, and positive otherwise.

    h_δ(x) = 0 only at x = 0, so a mean of them is zero iff every TD error is.
    """
    assert_zero_exactly_on_target(NAME, backend, case)


@verifies
@pytest.mark.parametrize("backend", BACKENDS)
@given(case=huber_loss_cases(), data=st.data())
def test_actions_not_taken_do_not_matter(
    backend: tuple[str, str], case: Case, data: st.DataObject
) -> None:
    """Changing the value of an action that was not taken leaves the loss unchanged.

    Only Q(s_i, a_i) enters the sum.
    """
    assert_untaken_actions_do_not_matter(NAME, backend, case, data.draw(floats(-100.0, 100.0)))


@verifies
@pytest.mark.parametrize("backend", BACKENDS)
@given(case=huber_loss_cases())
def test_is_a_mean_not_a_sum(backend: tuple[str, str], case: Case) -> None:
    """Repeating the batch twice leaves the loss unchanged: it is a mean over transitions."""
    twice = {
        key: np.concatenate([value, value]) if isinstance(value, np.ndarray) else value
        for key, value in case.items()
    }
    (loss,) = run(NAME, backend, case)
    (loss_twice,) = run(NAME, backend, twice)
    assert close(loss, loss_twice, backend[1], _scale(case), ulps=4 * len(case["target"]) + 8)


@verifies
@pytest.mark.parametrize("backend", BACKENDS)
def test_worked_example(backend: tuple[str, str]) -> None:
    """Errors x = [3, −0.5] with δ = 1: h = [1·(3 − ½), ½·0.25] = [2.5, 0.125], L = 1.3125; with
    δ = 4 both are quadratic, L = (4.5 + 0.125)/2 = 2.3125."""
    case: Case = {
        "q_values": np.array([[3.0, 7.0], [0.0, -1.0]]),
        "action": np.array([0, 1]),
        "target": np.array([0.0, -0.5]),
        "delta": 1.0,
    }
    (loss,) = run(NAME, backend, case)
    assert loss == 1.3125
    (loss,) = run(NAME, backend, {**case, "delta": 4.0})
    assert loss == 2.3125


@verifies
@needs_torch
@pytest.mark.parametrize("dtype", ["float32", "float64"])
@given(case=huber_loss_cases())
def test_delta_one_is_torchs_smooth_l1_loss_bit_for_bit(dtype: str, case: Case) -> None:
    """At δ = 1 the torch loss is torch's smooth_l1_loss of the taken values, value and gradient
    bit for bit (the DQN agent's Huber option relies on it).

    smooth_l1_loss(beta=β) is h_β/β, which is h_1 at β = 1.
    """
    import torch
    from torch.nn import functional

    from rlverify.torch import huber_td_loss

    q = torch.tensor(case["q_values"], dtype=getattr(torch, dtype))
    a = torch.tensor(case["action"])
    y = torch.tensor(case["target"], dtype=q.dtype)
    ours, theirs = q.clone().requires_grad_(True), q.clone().requires_grad_(True)
    value = huber_td_loss(ours, a, y, delta=1.0)
    expected = functional.smooth_l1_loss(theirs.gather(1, a[:, None]).squeeze(1), y)
    assert torch.equal(value, expected)
    value.backward()
    expected.backward()
    assert ours.grad is not None and theirs.grad is not None
    assert torch.equal(ours.grad, theirs.grad)


@verifies
@needs_torch
@given(case=huber_loss_cases())
def test_gradient_is_the_error_clipped_to_delta_over_n(case: Case) -> None:
    """∂L/∂Q(s_i, a) = clip(Q(s_i, a_i) − y_i, −δ, δ) / N for a = a_i and 0 for every other action.

    h_δ'(x) = x within δ and δ·sign(x) beyond it: the clipped error; the mean divides by N.
    """
    import torch

    from rlverify.torch import huber_td_loss

    q = torch.tensor(case["q_values"], requires_grad=True)
    loss = huber_td_loss(
        q, torch.tensor(case["action"]), torch.tensor(case["target"]), delta=case["delta"]
    )
    loss.backward()
    B = q.shape[0]
    expected = np.zeros_like(case["q_values"])
    delta = case["delta"]
    expected[np.arange(B), case["action"]] = np.clip(_errors(case), -delta, delta) / B
    assert q.grad is not None
    np.testing.assert_allclose(q.grad.numpy(), expected, rtol=1e-12, atol=1e-12)


@verifies
@given(case=huber_loss_cases(), data=st.data())
def test_reference_slope_is_the_clipped_error_by_central_differences(
    case: Case, data: st.DataObject
) -> None:
    """The reference's slope along Q(s_i, a_i) is clip(x_i, −δ, δ)/N away from the kink |x| = δ.

    Within h of the kink the secant mixes the two branches, so those draws are skipped.
    """
    B = len(case["target"])
    i = data.draw(st.integers(0, B - 1))
    x, delta = _errors(case)[i], case["delta"]
    h = 1e-4 * delta
    if abs(abs(x) - delta) <= 2 * h:
        return
    up, down = case["q_values"].copy(), case["q_values"].copy()
    up[i, case["action"][i]] += h
    down[i, case["action"][i]] -= h
    slope = (
        reference.huber_td_loss(up, case["action"], case["target"], delta=delta)
        - reference.huber_td_loss(down, case["action"], case["target"], delta=delta)
    ) / (2 * h)
    # The loss values (up to about 100·200) round at 1e-12 each; divided by 2h ≥ 2e-6 that is 1e-6.
    assert math.isclose(slope, np.clip(x, -delta, delta) / B, rel_tol=1e-6, abs_tol=1e-5)


@verifies
@needs_torch
def test_torch_lets_no_gradient_into_the_target() -> None:
    """No gradient reaches the target, even one computed from a tensor that requires it.

    y is a regression target: the semi-gradient of Q-learning treats it as a constant.
    """
    import torch

    from rlverify.torch import huber_td_loss

    q = torch.randn(4, 3, requires_grad=True)
    source = torch.randn(4, requires_grad=True)
    huber_td_loss(q, torch.tensor([0, 1, 2, 0]), source * 3, delta=0.5).backward()
    assert source.grad is None
    assert q.grad is not None


@verifies
@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize(
    ("delta", "pattern"),
    [
        (0.0, r"^delta must be > 0, got 0\.0$"),
        (-1.0, r"^delta must be > 0, got -1\.0$"),
        (math.nan, r"^delta must be > 0, got nan$"),
        (math.inf, r"^delta must be finite, got inf$"),
        (True, r"^delta must be a positive real number, got True$"),
        ("1", r"^delta must be a positive real number, got '1'$"),
    ],
)
def test_rejects_a_delta_that_is_not_positive(
    backend: tuple[str, str], delta: object, pattern: str
) -> None:
    """δ must be a positive finite number; the error names ``delta`` and the value."""
    case: Case = {
        "q_values": np.zeros((2, 3)),
        "action": np.array([0, 1]),
        "target": np.zeros(2),
        "delta": delta,
    }
    with pytest.raises(ValueError, match=pattern):
        run(NAME, backend, case)


@verifies
@pytest.mark.parametrize("backend", BACKENDS)
def test_rejects_a_column_target(backend: tuple[str, str]) -> None:
    """A [B, 1] target is refused: Q(s, a) [B] − y [B, 1] would broadcast to a [B, B] matrix."""
    case: Case = {
        "q_values": np.zeros((2, 3)),
        "action": np.array([0, 1]),
        "target": np.zeros((2, 1)),
        "delta": 1.0,
    }
    with pytest.raises(ValueError, match=r"target must have 1 dimension.*\(2, 1\)"):
        run(NAME, backend, case)


@verifies
@pytest.mark.parametrize("backend", BACKENDS)
def test_rejects_actions_outside_the_table(backend: tuple[str, str]) -> None:
    """An action index outside [0, A) is refused, naming ``action`` and the value."""
    case: Case = {
        "q_values": np.zeros((2, 3)),
        "action": np.array([0, 3]),
        "target": np.zeros(2),
        "delta": 1.0,
    }
    with pytest.raises(IndexError, match=r"action holds 3, outside the 3 actions of q_values"):
        run(NAME, backend, case)


@verifies
@pytest.mark.parametrize("backend", BACKENDS)
@given(case=huber_loss_cases())
def test_every_bad_argument_is_named(backend: tuple[str, str], case: Case) -> None:
    """Any argument of the wrong rank, of the wrong batch length, not finite (reference) or not a
    tensor (torch) is refused with an error that names that argument; so is an empty batch."""
    assert_bad_arguments_are_named(
        NAME, backend, case, batch=("q_values", "action", "target"), empty="q_values"
    )


@verifies
@pytest.mark.parametrize("backend", ["numpy", "torch"])
def test_delta_defaults_to_one(backend: str) -> None:
    """Without ``delta`` the loss is the one of δ = 1 (torch's ``smooth_l1_loss``): a TD error of 3
    costs 1 · (3 − ½) = 2.5, where δ = 2 would give 2 · (3 − 1) = 4."""
    if backend == "numpy":
        loss = reference.huber_td_loss(np.array([[3.0, 0.0]]), np.array([0]), np.array([0.0]))
    else:
        torch = pytest.importorskip("torch")
        from rlverify.torch import huber_td_loss

        q = torch.tensor([[3.0, 0.0]], dtype=torch.float64)
        loss = float(huber_td_loss(q, torch.tensor([0]), torch.tensor([0.0], dtype=torch.float64)))
    assert loss == 2.5
