"""Tests of SAC's squashed Gaussian: a = tanh(μ + σε), log π(a | s) = Σ_j [log N(ε_j) − log σ_j −
log(1 − tanh² u_j)]."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from rlverify import reference
from rlverify.registry import Case, DType
from rlverify.testing.strategies import float_arrays, floats, squashed_gaussian_cases
from tests.helpers import (
    TORCH_DTYPES,
    Implementation,
    assert_bad_arguments_are_named,
    assert_cross_check,
    assert_within_tolerance,
    implementations,
    needs_torch,
)

NAME = "squashed_gaussian"
verifies = pytest.mark.verifies(NAME)

HALF_LOG_2PI = 0.5 * math.log(2 * math.pi)


@verifies
@pytest.mark.parametrize("dtype", TORCH_DTYPES)
def test_torch_matches_reference(dtype: str) -> None:
    """The torch implementation agrees with the NumPy reference on every drawn case, saturated
    means (|μ| up to 30) included, within 16 ulps of the size of u summed over the actions."""
    assert_cross_check(NAME, dtype)  # type: ignore[arg-type]


@verifies
@pytest.mark.parametrize("squashed_gaussian", implementations(NAME))
@given(case=squashed_gaussian_cases())
def test_the_action_is_tanh_of_the_reparameterised_sample(
    squashed_gaussian: Implementation, case: Case
) -> None:
    """a = tanh(μ + e^{log σ} ε), inside [−1, 1].

    The sample is a deterministic function of the noise (the reparameterisation trick); a noise
    left unscaled, or σ taken for log σ, moves it.
    """
    action, _ = squashed_gaussian(case)
    u = case["mean"] + np.exp(case["log_std"]) * case["noise"]
    assert np.all(np.abs(action) <= 1.0)
    assert_within_tolerance(NAME, squashed_gaussian, case, [np.tanh(u)], [action])


@st.composite
def unsaturated_cases(draw: st.DrawFn) -> Case:
    """Cases with |u| ≤ 4, where tanh u is at most 1 − 7e-4 and atanh(a) recovers u to about
    1e-12 in float64."""
    B, A = draw(st.integers(1, 8)), draw(st.integers(1, 3))
    return {
        "mean": draw(float_arrays((B, A), -2.0, 2.0)),
        "log_std": draw(float_arrays((B, A), -3.0, 0.0)),
        "noise": draw(float_arrays((B, A), -2.0, 2.0)),
    }


@verifies
@needs_torch
@pytest.mark.parametrize("squashed_gaussian", implementations(NAME))
@given(case=unsaturated_cases())
def test_log_prob_is_torch_distributions_tanh_transformed_normal(
    squashed_gaussian: Implementation, case: Case
) -> None:
    """log π equals torch.distributions' TransformedDistribution(Normal(μ, σ), TanhTransform())
    log-density at a, summed over the action dimensions, away from saturation.

    An independent derivation of the same density: torch inverts a = tanh u and subtracts the
    log-Jacobian of tanh. A missing correction, its sign flipped, the + 1e-6 in the logarithm
    (off by 1e-6 / (1 − a²) per dimension) or a mean over the dimensions all differ from it.
    """
    import torch
    from torch.distributions import Normal, TanhTransform, TransformedDistribution

    _, log_prob = squashed_gaussian(case)
    mean, std = torch.tensor(case["mean"]), torch.tensor(case["log_std"]).exp()
    tanh_normal = TransformedDistribution(Normal(mean, std), TanhTransform())
    u = mean + std * torch.tensor(case["noise"])
    expected = tanh_normal.log_prob(torch.tanh(u)).sum(dim=1).numpy()
    scale = 1e-9 if squashed_gaussian.dtype == "float64" else 3e-4
    np.testing.assert_allclose(log_prob, expected, rtol=0, atol=scale * case["mean"].shape[1])


@verifies
@pytest.mark.parametrize("squashed_gaussian", implementations(NAME))
@pytest.mark.parametrize("u", [30.0, -30.0, 19.0, 100.0])
def test_log_prob_stays_finite_at_saturation(squashed_gaussian: Implementation, u: float) -> None:
    """At |u| = 30 (and 19, and 100) tanh u rounds to ±1, so log(1 − tanh² u) would be −inf and
    log π +inf; the stable form gives the exact log π = −½ log 2π − 2(log 2 − |u|) (with σ = 1 and
    ε = 0, so u = μ), finite, in float32 as in float64.

    The naive logarithm fails here with inf, the + 1e-6 form with log π ≈ 12.9 instead of ≈ 57.3
    at |u| = 30.
    """
    case = {"mean": np.array([[u]]), "log_std": np.array([[0.0]]), "noise": np.array([[0.0]])}
    action, log_prob = squashed_gaussian(case)
    assert np.all(np.isfinite(log_prob))
    exact = -HALF_LOG_2PI - 2.0 * (math.log(2.0) - abs(u) - math.log1p(math.exp(-2 * abs(u))))
    assert_within_tolerance(
        NAME, squashed_gaussian, case, [np.array([[math.tanh(u)]]), [exact]], [action, log_prob]
    )


@verifies
@pytest.mark.parametrize("squashed_gaussian", implementations(NAME))
@given(mean=floats(-1.0, 1.0), log_std=floats(-1.5, 0.5))
def test_the_density_integrates_to_one(
    squashed_gaussian: Implementation, mean: float, log_std: float
) -> None:
    """∫_{−1}^{1} π(a) da = 1 for one action dimension, by the trapezoid rule over a.

    The grid over (−1, 1) is a = tanh u for u on a uniform grid over μ ± 12σ (the change of
    variables puts points where the density lives, near ±1 too); the noise of each point is
    ε = (u − μ)/σ, and π(a) = exp(log π). A missing or sign-flipped tanh correction makes it
    ∫ N(u)(1 − tanh² u)^{±1} du ≠ 1.
    """
    sigma = math.exp(log_std)
    u = np.linspace(mean - 12 * sigma, mean + 12 * sigma, 20001)
    case = {
        "mean": np.full((u.size, 1), mean),
        "log_std": np.full((u.size, 1), log_std),
        "noise": ((u - mean) / sigma)[:, None],
    }
    _, log_prob = squashed_gaussian(case)
    density, a = np.exp(log_prob), np.tanh(u)
    # The trapezoid rule written out (numpy.trapezoid is NumPy 2's; the matrix runs 1.26).
    total = float(np.sum((density[1:] + density[:-1]) / 2 * np.diff(a)))
    assert abs(total - 1.0) < 1e-3, total


@verifies
@pytest.mark.parametrize("squashed_gaussian", implementations(NAME))
@given(case=squashed_gaussian_cases())
def test_log_prob_sums_the_action_dimensions(squashed_gaussian: Implementation, case: Case) -> None:
    """The log-density of a vector of independent dimensions is the sum of each dimension's: one
    call per column, summed, gives the joint log π.

    Averaging over the dimensions instead agrees only when A = 1.
    """
    action, log_prob = squashed_gaussian(case)
    A = case["mean"].shape[1]
    columns = [
        squashed_gaussian({key: case[key][:, [j]] for key in ("mean", "log_std", "noise")})
        for j in range(A)
    ]
    summed = np.sum([column_log_prob for _, column_log_prob in columns], axis=0)
    joined = np.concatenate([column_action for column_action, _ in columns], axis=1)
    np.testing.assert_array_equal(joined, action)
    assert_within_tolerance(NAME, squashed_gaussian, case, [action, summed], [action, log_prob])


@verifies
@pytest.mark.parametrize("squashed_gaussian", implementations(NAME))
@pytest.mark.parametrize(
    ("mean", "log_std", "noise", "action", "log_prob"),
    [
        (0.0, 0.0, 0.0, 0.0, -HALF_LOG_2PI),  # u = 0: tanh' = 1, no correction
        # u = ½ + e^0·1 = 1.5: −½ − ½ log 2π − log(1 − tanh² 1.5)
        (0.5, 0.0, 1.0, math.tanh(1.5), -0.5 - HALF_LOG_2PI - math.log(1 - math.tanh(1.5) ** 2)),
        # σ = e^{−1}: u = 1 − 2e^{−1}; −2 − ½ log 2π + 1 − log(1 − tanh² u)
        (
            1.0,
            -1.0,
            -2.0,
            math.tanh(1 - 2 / math.e),
            -2.0 - HALF_LOG_2PI + 1.0 - math.log(1 - math.tanh(1 - 2 / math.e) ** 2),
        ),
    ],
)
def test_worked_examples(
    squashed_gaussian: Implementation,
    mean: float,
    log_std: float,
    noise: float,
    action: float,
    log_prob: float,
) -> None:
    """One action dimension worked by hand with the naive log(1 − tanh² u), exact away from
    saturation."""
    case = {
        "mean": np.array([[mean]]),
        "log_std": np.array([[log_std]]),
        "noise": np.array([[noise]]),
    }
    got = squashed_gaussian(case)
    assert_within_tolerance(NAME, squashed_gaussian, case, [[[action]], [log_prob]], got)


@verifies
@pytest.mark.parametrize("squashed_gaussian", implementations(NAME))
@given(case=squashed_gaussian_cases())
def test_every_bad_argument_is_named(squashed_gaussian: Implementation, case: Case) -> None:
    """Any argument of the wrong rank (a [B] or [B, A, 1] array), of another batch length, not
    finite (reference) or not a tensor (torch) is refused with an error that names it."""
    assert_bad_arguments_are_named(
        NAME, squashed_gaussian, case, batch=("mean", "log_std", "noise")
    )


@verifies
@pytest.mark.parametrize("squashed_gaussian", implementations(NAME))
@given(case=squashed_gaussian_cases())
def test_rejects_shapes_that_do_not_pair_up(squashed_gaussian: Implementation, case: Case) -> None:
    """A log_std of another action dimension than the mean, or noise of another shape than both,
    is refused naming the arguments and their shapes (a [B, 1] noise would broadcast)."""
    wider = np.concatenate([case["log_std"], case["log_std"][:, :1]], axis=1)
    with pytest.raises(
        ValueError, match=r"^mean and log_std must have the same shape \[B, A\], got mean"
    ):
        squashed_gaussian({**case, "log_std": wider})
    with pytest.raises(
        ValueError, match=r"^noise has shape \(\d+, \d+\) but mean and log_std have shape"
    ):
        squashed_gaussian({**case, "noise": np.concatenate([case["noise"], case["noise"]], axis=1)})


@verifies
def test_reference_refuses_a_log_std_whose_exponential_overflows() -> None:
    """A finite log_std whose e^{log σ} overflows float64 makes u infinite: the reference refuses it,
    naming log_std and the value, instead of returning NaN."""
    with pytest.raises(
        ValueError, match=r"overflows at row 0, action 1: log_std = 800\.0 is too large"
    ):
        reference.squashed_gaussian(np.zeros((1, 2)), np.array([[0.0, 800.0]]), np.ones((1, 2)))


@verifies
@needs_torch
@given(case=squashed_gaussian_cases())
def test_torch_gradient_flows_through_the_sample(case: Case) -> None:
    """∂ log π / ∂μ_j = 2 tanh u_j and ∂a_j / ∂μ_j = 1 − tanh² u_j: the sample u = μ + σε carries
    the gradient (the reparameterisation trick), so log π's derivative in μ is the
    log-determinant's slope alone (log N(ε) does not move with μ when ε is given)."""
    import torch

    from rlverify.torch import squashed_gaussian

    mean = torch.tensor(case["mean"], requires_grad=True)
    log_std = torch.tensor(case["log_std"])
    action, log_prob = squashed_gaussian(mean, log_std, torch.tensor(case["noise"]))
    (d_log_prob,) = torch.autograd.grad(log_prob.sum(), mean, retain_graph=True)
    (d_action,) = torch.autograd.grad(action.sum(), mean)
    a = action.detach()
    torch.testing.assert_close(d_log_prob, 2 * a, rtol=1e-12, atol=1e-12)
    torch.testing.assert_close(d_action, 1 - a**2, rtol=1e-12, atol=1e-12)


@verifies
@needs_torch
def test_torch_checks_without_reading_values() -> None:
    """On tensors of torch's meta device, which hold no values, the torch function runs and
    returns the right shapes: its checks read shapes and dtypes only, so on an accelerator it never
    waits for the device. A wrong shape is still refused there."""
    from rlverify.torch import squashed_gaussian
    from tests.helpers import meta_tensor

    action, log_prob = squashed_gaussian(
        meta_tensor((5, 2)), meta_tensor((5, 2)), meta_tensor((5, 2))
    )
    assert action.shape == (5, 2) and log_prob.shape == (5,)
    with pytest.raises(ValueError, match=r"^noise has shape \(5, 1\)"):
        squashed_gaussian(meta_tensor((5, 2)), meta_tensor((5, 2)), meta_tensor((5, 1)))


@verifies
@needs_torch
@pytest.mark.parametrize("dtype", ["float32", "float64"])
def test_the_kit_names_the_epsilon_form_in_code_written_like_stable_baselines3(
    dtype: DType,
) -> None:
    """Stable-Baselines3 writes log π as Normal(μ, σ).log_prob(u) − log(1 − tanh² u + 1e-6): the
    kit names epsilon_in_log_det, in float32 too, where 1 − a² is computed by a cancellation that
    the bug's tolerance allows for (the exact form has none)."""
    import torch
    from torch.distributions import Normal

    from rlverify.testing import EquationMismatch, check_equation

    def log_density_with_epsilon(
        mean: torch.Tensor, log_std: torch.Tensor, noise: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        std = log_std.exp()
        u = mean + std * noise
        action = torch.tanh(u)
        log_prob = Normal(mean, std).log_prob(u) - torch.log(1 - action**2 + 1e-6)
        return action, log_prob.sum(dim=1)

    with pytest.raises(EquationMismatch) as caught:
        check_equation(
            NAME, log_density_with_epsilon, max_examples=50, dtypes=[dtype], shrink=False
        )
    assert caught.value.bugs[:1] == ("epsilon_in_log_det",)
