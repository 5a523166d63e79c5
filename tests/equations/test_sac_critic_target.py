"""Tests of the SAC critic target y = r + γ(1 − d)(min_k Q′_k(s′, a′) − α log π(a′ | s′)),
(a′, log π) = squashed_gaussian(π(s′), ε′)."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from rlverify import reference
from rlverify.registry import Case, MLPParams, get_equation
from rlverify.testing.strategies import sac_target_cases
from tests.helpers import (
    TORCH_DTYPES,
    Backendish,
    Implementation,
    assert_bad_arguments_are_named,
    assert_cross_check,
    assert_within_tolerance,
    implementations,
    library_and_dtype,
    needs_torch,
)

NAME = "sac_critic_target"
verifies = pytest.mark.verifies(NAME)


def _next_action(case: Case) -> tuple[np.ndarray, np.ndarray]:
    """(a′, log π(a′ | s′)) from the reference, in float64."""
    mean, log_std = case["actor"].numpy_gaussian_actor()(case["next_state"])
    return reference.squashed_gaussian(mean, log_std, case["noise"])


def _smallest_critic(case: Case, actions: np.ndarray) -> np.ndarray:
    values = [
        critic.numpy_critic()(case["next_state"], actions) for critic in case["target_critics"]
    ]
    smallest: np.ndarray = np.min(values, axis=0)
    return smallest


@verifies
@pytest.mark.parametrize("dtype", TORCH_DTYPES)
def test_torch_matches_reference(dtype: str) -> None:
    """The torch implementation agrees with the NumPy reference on every drawn case (a Gaussian
    actor, one to three critics in both layouts, α in [0, 2])."""
    assert_cross_check(NAME, dtype)  # type: ignore[arg-type]


@verifies
@pytest.mark.parametrize("sac_critic_target", implementations(NAME))
@given(case=sac_target_cases())
def test_alpha_zero_is_the_clipped_double_q_target_at_the_squashed_action(
    sac_critic_target: Implementation, case: Case
) -> None:
    """With α = 0, y = r + γ(1 − d) min_k Q′_k(s′, tanh(μ(s′) + σ(s′)ε′)).

    The entropy term vanishes and what is left is TD3's clipped double Q, at the squashed sample of
    the current actor. The largest critic, their mean, the first one alone or a missing terminal
    mask each differ from it.
    """
    case = {**case, "alpha": 0.0}
    (y,) = sac_critic_target(case)
    actions, _ = _next_action(case)
    continues = 1.0 - case["terminated"]
    expected = case["reward"] + case["gamma"] * continues * _smallest_critic(case, actions)
    assert_within_tolerance(NAME, sac_critic_target, case, [expected], [y])


def _shifted(critic: MLPParams, by: float) -> MLPParams:
    """The critic plus a constant: its output bias moved by ``by``."""
    biases = (*critic.biases[:-1], critic.biases[-1] + by)
    return dataclasses.replace(critic, biases=biases)


@verifies
@pytest.mark.parametrize("sac_critic_target", implementations(NAME))
@given(case=sac_target_cases())
def test_a_terminated_row_never_bootstraps_a_truncated_one_does(
    sac_critic_target: Implementation, case: Case
) -> None:
    """Where d_i, y_i = r_i whatever the critics say; every other row (a truncated transition is
    stored with terminated False) moves by γ when every target critic moves by 1.

    γ(1 − d_i) multiplies the whole soft value, so a constant added to every critic reaches y_i as
    γ(1 − d_i) times that constant: 0 at a terminal state, γ elsewhere.
    """
    (y,) = sac_critic_target(case)
    critics = [_shifted(critic, 1.0) for critic in case["target_critics"]]
    (moved,) = sac_critic_target({**case, "target_critics": critics})
    done = case["terminated"]
    np.testing.assert_array_equal(y[done], case["reward"][done])
    np.testing.assert_array_equal(moved[done], case["reward"][done])
    expected = y + case["gamma"] * (1.0 - done)
    assert_within_tolerance(NAME, sac_critic_target, case, [expected], [moved])


@verifies
@pytest.mark.parametrize("sac_critic_target", implementations(NAME))
@given(case=sac_target_cases())
def test_the_entropy_term_is_minus_alpha_log_pi_inside_the_bootstrap(
    sac_critic_target: Implementation, case: Case
) -> None:
    """y(α) − y(0) = −α γ (1 − d) log π(a′ | s′), log π from squashed_gaussian.

    y is affine in α with that slope: an entropy term added instead of subtracted, left out,
    outside the discount, or from a log-density without its tanh correction breaks it.
    """
    (y,) = sac_critic_target(case)
    (without,) = sac_critic_target({**case, "alpha": 0.0})
    _, log_prob = _next_action(case)
    slope = case["gamma"] * (1.0 - case["terminated"]) * log_prob
    assert_within_tolerance(NAME, sac_critic_target, case, [without - case["alpha"] * slope], [y])


@verifies
@pytest.mark.parametrize("sac_critic_target", implementations(NAME))
@given(case=sac_target_cases(), data=st.data())
def test_the_target_takes_the_smallest_critic(
    sac_critic_target: Implementation, case: Case, data: st.DataObject
) -> None:
    """A critic given twice counts once and the order of the critics does not matter, bit for bit;
    another critic can only lower y where it bootstraps.

    min_k does not depend on the order or on repeats, and a larger set has no larger minimum.
    """
    critics = case["target_critics"]
    (y,) = sac_critic_target(case)
    (more,) = sac_critic_target(
        {**case, "target_critics": [*critics, data.draw(st.sampled_from(critics))]}
    )
    (permuted,) = sac_critic_target({**case, "target_critics": data.draw(st.permutations(critics))})
    np.testing.assert_array_equal(more, y)
    np.testing.assert_array_equal(permuted, y)
    (first,) = sac_critic_target({**case, "target_critics": critics[:1]})
    bootstraps = ~case["terminated"]
    (slack,) = get_equation(NAME).tolerance.bound(case, sac_critic_target.dtype, [first])  # type: ignore[arg-type]
    assert np.all(y[bootstraps] <= first[bootstraps] + slack[bootstraps])


@verifies
@needs_torch
@given(case=sac_target_cases())
def test_torch_computes_the_target_without_gradient(case: Case) -> None:
    """The target carries no gradient and leaves the actor's and the critics' .grad as they were:
    it is a regression target, made under no_grad."""
    args, kwargs = get_equation(NAME).arguments(case, "torch", "float32")
    for tensor in args:
        if tensor.is_floating_point():
            tensor.requires_grad_(True)
    y = get_equation(NAME).torch(*args, **kwargs)
    assert not y.requires_grad
    networks = [kwargs["actor"], *kwargs["target_critics"]]
    assert all(p.grad is None for network in networks for p in network.parameters())


@verifies
@pytest.mark.parametrize("sac_critic_target", implementations(NAME))
@given(case=sac_target_cases())
def test_every_bad_argument_is_named(sac_critic_target: Implementation, case: Case) -> None:
    """Any array argument of the wrong rank (a [B, 1] reward or terminated where [B] belongs), of
    another batch length, not finite (reference) or not a tensor (torch) is refused with an error
    that names it."""
    assert_bad_arguments_are_named(
        NAME, sac_critic_target, case, batch=("reward", "next_state", "terminated", "noise")
    )


@verifies
@pytest.mark.parametrize("sac_critic_target", implementations(NAME))
@given(case=sac_target_cases())
def test_rejects_noise_that_does_not_fit_the_actions_and_flags_that_are_not_boolean(
    sac_critic_target: Implementation, case: Case
) -> None:
    """Noise of another action dimension than the actor's means is refused naming noise and both
    shapes; 0/1 floats for terminated are refused, not guessed at."""
    wider = np.concatenate([case["noise"], case["noise"][:, :1]], axis=1)
    with pytest.raises(ValueError, match=r"^noise has shape \(\d+, \d+\) but actor returns means"):
        sac_critic_target({**case, "noise": wider})
    with pytest.raises(ValueError, match=r"^terminated must be (a )?boolean"):
        sac_critic_target({**case, "terminated": case["terminated"].astype(np.float64)})


def _hand_case(backend: Backendish, **changes: Any) -> Any:
    """Two transitions, π ≡ (μ = 0, log σ = 0), ε′ = 0 (so a′ = 0 and log π = −½ log 2π),
    Q′_1(s, a) = 1 + a, Q′_2(s, a) = 2 + a, r = 1, γ = ½, α = 1, with ``changes`` to the keyword
    arguments (networks as functions of NumPy arrays, wrapped for torch)."""
    arrays = {
        "reward": np.ones(2),
        "next_state": np.zeros((2, 3)),
        "terminated": np.array([False, True]),
        "noise": np.zeros((2, 1)),
    }
    keywords: dict[str, Any] = {
        "actor": lambda s: (np.zeros((len(s), 1)), np.zeros((len(s), 1))),
        "target_critics": [lambda s, a: 1 + a[:, 0], lambda s, a: 2 + a[:, 0]],
        "gamma": 0.5,
        "alpha": 1.0,
        **changes,
    }
    library, dtype_name = library_and_dtype(backend)
    if library == "numpy":
        return reference.sac_critic_target(*arrays.values(), **keywords)
    import torch

    from rlverify import torch as rlt

    dtype = getattr(torch, dtype_name)
    actor = keywords["actor"]

    def torch_actor(s: Any) -> Any:
        output = actor(s.numpy())
        if isinstance(output, tuple):
            return tuple(torch.tensor(part, dtype=dtype) for part in output)
        return torch.tensor(output, dtype=dtype)

    keywords["actor"] = torch_actor
    critics = keywords["target_critics"]
    if type(critics) is list:
        keywords["target_critics"] = [
            lambda s, a, critic=critic: torch.tensor(critic(s.numpy(), a.numpy()), dtype=dtype)
            for critic in critics
        ]
    tensors = [
        torch.tensor(value) if value.dtype == bool else torch.tensor(value, dtype=dtype)
        for value in arrays.values()
    ]
    return rlt.sac_critic_target(*tensors, **keywords)


@verifies
@pytest.mark.parametrize("sac_critic_target", implementations(NAME))
def test_worked_example(sac_critic_target: Implementation) -> None:
    """y = 1 + ½(min(1, 2) − 1 · (−½ log 2π)) = 1.5 + ¼ log 2π where the episode goes on, and
    y = r = 1 where it terminated."""
    y = np.asarray(_hand_case(sac_critic_target), dtype=np.float64)
    np.testing.assert_allclose(y, [1.5 + 0.25 * math.log(2 * math.pi), 1.0], rtol=1e-6)


@verifies
@pytest.mark.parametrize("sac_critic_target", implementations(NAME))
def test_bad_scalars_and_misbehaving_networks_are_named(sac_critic_target: Implementation) -> None:
    """α < 0 (or not a finite number), γ outside [0, 1], an actor that returns one array instead of
    (mean, log_std), or a mean and log_std of different shapes, and no target critic at all, are
    each refused naming the argument and the value."""
    for alpha, pattern in [
        (-0.1, r"^alpha must be >= 0, got -0\.1$"),
        (math.nan, r"^alpha must be finite, got nan$"),
        (True, r"^alpha must be a finite real number, got True$"),
    ]:
        with pytest.raises(ValueError, match=pattern):
            _hand_case(sac_critic_target, alpha=alpha)
    for gamma in (1.5, -0.25):
        with pytest.raises(ValueError, match=rf"^gamma must be in \[0, 1\], got {gamma}$"):
            _hand_case(sac_critic_target, gamma=gamma)
    with pytest.raises(ValueError, match=r"^actor must return the pair \(mean, log_std\)"):
        _hand_case(sac_critic_target, actor=lambda s: np.zeros((len(s), 1)))
    with pytest.raises(ValueError, match=r"^actor must map states .* one shape \[B, A\]"):
        _hand_case(
            sac_critic_target, actor=lambda s: (np.zeros((len(s), 1)), np.zeros((len(s), 2)))
        )
    with pytest.raises(ValueError, match=r"^target_critics is empty; give one critic or more$"):
        _hand_case(sac_critic_target, target_critics=[])
    critic: Any = lambda s, a: 1 + a[:, 0]  # noqa: E731
    with pytest.raises(
        TypeError, match=r"^target_critics must be a sequence of critics, got function$"
    ):
        _hand_case(sac_critic_target, target_critics=critic)


@verifies
@needs_torch
def test_torch_checks_without_reading_values() -> None:
    """On meta tensors (no values), with an actor and critics that return meta tensors, the target
    comes back [B] without reading a value: the checks read shapes only."""
    import torch

    from rlverify.torch import sac_critic_target
    from tests.helpers import meta_tensor

    B, A = 6, 2
    y = sac_critic_target(
        meta_tensor((B,)),
        meta_tensor((B, 3)),
        meta_tensor((B,), dtype=torch.bool),
        meta_tensor((B, A)),
        actor=lambda s: (meta_tensor((B, A)), meta_tensor((B, A))),
        target_critics=[lambda s, a: meta_tensor((B, 1)), lambda s, a: meta_tensor((B,))],
        gamma=0.99,
        alpha=0.2,
    )
    assert y.shape == (B,) and y.device.type == "meta"
