"""Tests of the Huber TD loss L = 1/N Σ h_δ(Q(s_i, a_i; θ) − y_i)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from rlverify import reference
from rlverify.registry import Case
from rlverify.testing.strategies import floats, huber_loss_cases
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
@pytest.mark.parametrize("huber_td_loss", implementations(NAME))
@given(case=huber_loss_cases())
def test_is_half_the_squared_error_while_every_error_is_within_delta(
    huber_td_loss: Implementation, case: Case
) -> None:
    """With δ at least every |x_i|, the loss is half the mean squared TD error, ½·dqn_loss.

    Every error then falls on the quadratic branch, h_δ(x) = ½x².
    """
    delta = float(np.abs(_errors(case)).max()) + 1.0
    (loss,) = huber_td_loss({**case, "delta": delta})
    half_mse = 0.5 * float(np.mean(_errors(case) ** 2))
    assert close(
        loss, half_mse, huber_td_loss.dtype, _scale(case), ulps=4 * len(case["target"]) + 8
    )


@verifies
@pytest.mark.parametrize("huber_td_loss", implementations(NAME))
@given(case=huber_loss_cases())
def test_is_linear_in_the_errors_beyond_delta(huber_td_loss: Implementation, case: Case) -> None:
    """With every |x_i| > δ, the loss is δ(mean |x_i| − ½δ).

    Every error then falls on the linear branch, h_δ(x) = δ(|x| − ½δ).
    """
    smallest = float(np.abs(_errors(case)).min())
    if smallest < 1e-6:
        return  # an error of 0 lies within every δ > 0 (and a tiny δ underflows in float32)
    delta = smallest / 2
    (loss,) = huber_td_loss({**case, "delta": delta})
    expected = delta * (float(np.mean(np.abs(_errors(case)))) - 0.5 * delta)
    assert close(
        loss, expected, huber_td_loss.dtype, _scale(case), ulps=4 * len(case["target"]) + 8
    )


@verifies
@pytest.mark.parametrize("huber_td_loss", implementations(NAME))
@given(case=huber_loss_cases())
def test_lies_below_both_the_square_and_the_absolute_error(
    huber_td_loss: Implementation, case: Case
) -> None:
    """0 ≤ L ≤ ½ mean x² and L ≤ δ mean |x|.

    ½x² − h_δ(x) = ½(|x| − δ)² ≥ 0 beyond δ, and δ|x| − h_δ(x) is δ|x| − ½x² ≥ 0 within δ or ½δ²
    beyond it: the Huber loss is the smaller of the two shapes it joins.
    """
    (loss,) = huber_td_loss(case)
    x = _errors(case)
    slack = (
        8 * len(x) * np.finfo(np.float32 if huber_td_loss.dtype == "float32" else np.float64).eps
    )
    tolerance = slack * _scale(case)
    assert -tolerance <= loss <= 0.5 * float(np.mean(x**2)) + tolerance
    assert loss <= case["delta"] * float(np.mean(np.abs(x))) + tolerance


@verifies
@pytest.mark.parametrize("huber_td_loss", implementations(NAME))
@given(case=huber_loss_cases())
def test_scaling_errors_and_delta_by_two_scales_the_loss_by_four(
    huber_td_loss: Implementation, case: Case
) -> None:
    """L(2Q, 2y; 2δ) = 4 L(Q, y; δ).

    h_{kδ}(kx) = k² h_δ(x) on both branches: ½(kx)² = k²·½x² and kδ(k|x| − ½kδ) = k²·δ(|x| − ½δ).
    Doubling is exact in floating point, so only an underflowing square can make the two differ.
    A loss that ignores δ, or smooth_l1_loss(beta=δ) (h_δ/δ), scales differently.
    """
    doubled = {**case, "q_values": 2 * case["q_values"], "target": 2 * case["target"]}
    (loss,) = huber_td_loss(case)
    (loss_doubled,) = huber_td_loss({**doubled, "delta": 2 * case["delta"]})
    assert close(loss_doubled, 4 * loss, huber_td_loss.dtype, _scale(case), ulps=1)


@verifies
@pytest.mark.parametrize("huber_td_loss", implementations(NAME))
@given(case=huber_loss_cases())
def test_zero_exactly_when_predictions_hit_the_targets(
    huber_td_loss: Implementation, case: Case
) -> None:
    """The loss is zero when Q(s_i, a_i) = y_i for every i, and positive otherwise.

    h_δ(x) = 0 only at x = 0, so a mean of them is zero iff every TD error is.
    """
    assert_zero_exactly_on_target(NAME, huber_td_loss, case)


@verifies
@pytest.mark.parametrize("huber_td_loss", implementations(NAME))
@given(case=huber_loss_cases(), data=st.data())
def test_actions_not_taken_do_not_matter(
    huber_td_loss: Implementation, case: Case, data: st.DataObject
) -> None:
    """Changing the value of an action that was not taken leaves the loss unchanged.

    Only Q(s_i, a_i) enters the sum.
    """
    assert_untaken_actions_do_not_matter(
        NAME, huber_td_loss, case, data.draw(floats(-100.0, 100.0))
    )


@verifies
@pytest.mark.parametrize("huber_td_loss", implementations(NAME))
@given(case=huber_loss_cases())
def test_is_a_mean_not_a_sum(huber_td_loss: Implementation, case: Case) -> None:
    """Repeating the batch twice leaves the loss unchanged: it is a mean over transitions."""
    twice = {
        key: np.concatenate([value, value]) if isinstance(value, np.ndarray) else value
        for key, value in case.items()
    }
    (loss,) = huber_td_loss(case)
    (loss_twice,) = huber_td_loss(twice)
    assert close(
        loss, loss_twice, huber_td_loss.dtype, _scale(case), ulps=4 * len(case["target"]) + 8
    )


@verifies
@pytest.mark.parametrize("huber_td_loss", implementations(NAME))
def test_worked_example(huber_td_loss: Implementation) -> None:
    """Errors x = [3, −0.5] with δ = 1: h = [1·(3 − ½), ½·0.25] = [2.5, 0.125], L = 1.3125; with
    δ = 4 both are quadratic, L = (4.5 + 0.125)/2 = 2.3125."""
    case: Case = {
        "q_values": np.array([[3.0, 7.0], [0.0, -1.0]]),
        "action": np.array([0, 1]),
        "target": np.array([0.0, -0.5]),
        "delta": 1.0,
    }
    (loss,) = huber_td_loss(case)
    assert loss == 1.3125
    (loss,) = huber_td_loss({**case, "delta": 4.0})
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
@pytest.mark.parametrize("huber_td_loss", implementations(NAME))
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
    huber_td_loss: Implementation, delta: object, pattern: str
) -> None:
    """δ must be a positive finite number; the error names ``delta`` and the value."""
    case: Case = {
        "q_values": np.zeros((2, 3)),
        "action": np.array([0, 1]),
        "target": np.zeros(2),
        "delta": delta,
    }
    with pytest.raises(ValueError, match=pattern):
        huber_td_loss(case)


@verifies
@pytest.mark.parametrize("huber_td_loss", implementations(NAME))
def test_rejects_a_column_target(huber_td_loss: Implementation) -> None:
    """A [B, 1] target is refused: Q(s, a) [B] − y [B, 1] would broadcast to a [B, B] matrix."""
    case: Case = {
        "q_values": np.zeros((2, 3)),
        "action": np.array([0, 1]),
        "target": np.zeros((2, 1)),
        "delta": 1.0,
    }
    with pytest.raises(ValueError, match=r"target must have 1 dimension.*\(2, 1\)"):
        huber_td_loss(case)


@verifies
@pytest.mark.parametrize("huber_td_loss", implementations(NAME))
def test_rejects_actions_outside_the_table(huber_td_loss: Implementation) -> None:
    """An action index outside [0, A) is refused, naming ``action`` and the value."""
    case: Case = {
        "q_values": np.zeros((2, 3)),
        "action": np.array([0, 3]),
        "target": np.zeros(2),
        "delta": 1.0,
    }
    with pytest.raises(IndexError, match=r"action holds 3, outside the 3 actions of q_values"):
        huber_td_loss(case)


@verifies
@pytest.mark.parametrize("huber_td_loss", implementations(NAME))
@given(case=huber_loss_cases())
def test_every_bad_argument_is_named(huber_td_loss: Implementation, case: Case) -> None:
    """Any argument of the wrong rank, of the wrong batch length, not finite (reference) or not a
    tensor (torch) is refused with an error that names that argument; so is an empty batch."""
    assert_bad_arguments_are_named(
        NAME, huber_td_loss, case, batch=("q_values", "action", "target"), empty="q_values"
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
        got_reference = reference.huber_td_loss(q, a, y, delta=1.0)
        got_torch = rlt.huber_td_loss(torch.tensor(q), torch.tensor(a), torch.tensor(y), delta=1.0)
    assert got_reference == float(got_torch)
    assert got_reference == (2e200 / 2 if scale == 1e200 else float("inf"))


@verifies
@needs_torch
def test_tensors_on_different_devices_are_named() -> None:
    """The meta device stands in for an accelerator: the error names each argument's device,
    where torch's own says only 'Tensor on device meta is not on the expected device cpu'."""
    import torch

    from rlverify import torch as rlt

    B, A = 3, 2
    with pytest.raises(ValueError, match=r"^tensors on different devices: ") as error:
        rlt.huber_td_loss(torch.zeros(B, A), torch.zeros(B, dtype=torch.long), meta_tensor((B,)))
    assert "target on meta" in str(error.value)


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
    loss = rlt.huber_td_loss(meta_tensor((B, A)), action, meta_tensor((B,)))
    assert loss.device.type == "meta" and loss.shape == ()
