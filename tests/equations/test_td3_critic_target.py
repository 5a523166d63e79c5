"""Tests of the TD3 critic target y = r + γ(1 − d) min_k Q′_k(s′, clip(π′(s′) + clip(ε, −c, c), −1, 1))."""

from __future__ import annotations

import itertools
import math
from typing import Any

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from rlverify import reference
from rlverify.registry import Case
from rlverify.testing.strategies import td3_target_cases
from tests.helpers import (
    TORCH_DTYPES,
    Backendish,
    Implementation,
    assert_bad_arguments_are_named,
    assert_cross_check,
    close,
    implementations,
    library_and_dtype,
    needs_torch,
    run,
)

NAME = "td3_critic_target"
verifies = pytest.mark.verifies(NAME)


def _scale(case: Case) -> float:
    magnitude = max(critic.magnitude() for critic in case["target_critics"])
    return float(np.abs(case["reward"]).max() + magnitude * case["target_actor"].magnitude())


def _smoothed(case: Case) -> np.ndarray:
    """ã = clip(π′(s′) + clip(ε, −c, c), −1, 1), in float64."""
    actions = case["target_actor"].numpy_actor()(case["next_state"])
    c = case["noise_clip"]
    smoothed: np.ndarray = np.clip(actions + np.clip(case["noise"], -c, c), -1.0, 1.0)
    return smoothed


@verifies
@pytest.mark.parametrize("dtype", TORCH_DTYPES)
def test_torch_matches_reference(dtype: str) -> None:
    """The torch implementation agrees with the NumPy reference on every drawn case (one to three
    critics, both critic layouts), within 16 ulps of the networks' amplification."""
    assert_cross_check(NAME, dtype)  # type: ignore[arg-type]


@verifies
@pytest.mark.parametrize("td3_critic_target", implementations(NAME))
@given(case=td3_target_cases())
def test_terminal_transitions_get_the_reward(td3_critic_target: Implementation, case: Case) -> None:
    """y_i = r_i wherever d_i, and y = r for every i when γ = 0.

    The factor γ(1 − d_i) removes the bootstrap term: nothing of the critics remains.
    """
    (y,) = td3_critic_target(case)
    done = case["terminated"]
    np.testing.assert_array_equal(y[done], case["reward"][done])
    (y,) = td3_critic_target({**case, "gamma": 0.0})
    np.testing.assert_array_equal(y, case["reward"])


@verifies
@pytest.mark.parametrize("td3_critic_target", implementations(NAME))
@given(case=td3_target_cases())
def test_one_critic_without_noise_is_the_ddpg_target(
    td3_critic_target: Implementation, case: Case
) -> None:
    """With one critic and c = 0, the target is DDPG's, r + γ(1 − d) Q′(s′, π′(s′)).

    The noise is clipped to [0, 0], π′'s tanh actions already lie in [−1, 1], and the min over one
    critic is that critic.
    """
    critic = case["target_critics"][0]
    (y,) = td3_critic_target({**case, "target_critics": [critic], "noise_clip": 0.0})
    (ddpg,) = run("ddpg_critic_target", td3_critic_target, {**case, "target_critic": critic})
    np.testing.assert_array_equal(y, ddpg)


@verifies
@pytest.mark.parametrize("td3_critic_target", implementations(NAME))
@given(case=td3_target_cases(), data=st.data())
def test_the_target_takes_the_smallest_critic(
    td3_critic_target: Implementation, case: Case, data: st.DataObject
) -> None:
    """Another critic can only lower the target where it bootstraps; the order of the critics does
    not matter, and a critic given twice counts once.

    min_k over a larger set is no larger; a min does not depend on the order of its arguments or on
    repeats. A max, a mean or the first critic alone breaks one of these.
    """
    critics = case["target_critics"]
    (y,) = td3_critic_target(case)
    extra = data.draw(st.sampled_from(critics))
    order = data.draw(st.permutations(critics))
    (more,) = td3_critic_target({**case, "target_critics": [*critics, extra]})
    (permuted,) = td3_critic_target({**case, "target_critics": order})
    np.testing.assert_array_equal(more, y)  # a repeated critic changes nothing
    np.testing.assert_array_equal(permuted, y)
    (first,) = td3_critic_target({**case, "target_critics": critics[:1]})
    bootstraps = ~case["terminated"]
    slack = (
        16
        * np.finfo(np.float32 if td3_critic_target.dtype == "float32" else np.float64).eps
        * _scale(case)
    )
    assert np.all(y[bootstraps] <= first[bootstraps] + slack)


@verifies
@pytest.mark.parametrize("td3_critic_target", implementations(NAME))
@given(case=td3_target_cases())
def test_noise_beyond_the_clip_acts_as_the_clip(
    td3_critic_target: Implementation, case: Case
) -> None:
    """Replacing the noise by clip(ε, −c, c) changes nothing, bit for bit.

    The formula clips the noise before it reaches the action: ε and its clipped value give the same
    ã. Noise added unclipped would move the action further.
    """
    c = case["noise_clip"]
    (y,) = td3_critic_target(case)
    (clipped,) = td3_critic_target({**case, "noise": np.clip(case["noise"], -c, c)})
    np.testing.assert_array_equal(y, clipped)


class _Recording:
    """A NumPy critic that records the actions it is asked about."""

    def __init__(self, params: Any) -> None:
        self.critic = params.numpy_critic()
        self.actions: list[np.ndarray] = []

    def __call__(self, states: np.ndarray, actions: np.ndarray) -> np.ndarray:
        self.actions.append(np.array(actions, dtype=np.float64))
        values: np.ndarray = self.critic(states, actions)
        return values


@verifies
@given(case=td3_target_cases())
def test_every_critic_is_asked_about_the_smoothed_action(case: Case) -> None:
    """Each critic is evaluated once, at ã = clip(π′(s′) + clip(ε, −c, c), −1, 1), which lies in
    the action space [−1, 1].

    Target policy smoothing evaluates the critics near the target action, never outside the bounds
    a policy can act in.
    """
    critics = [_Recording(params) for params in case["target_critics"]]
    reference.td3_critic_target(
        case["reward"],
        case["next_state"],
        case["terminated"],
        case["noise"],
        target_actor=case["target_actor"].numpy_actor(),
        target_critics=critics,
        gamma=case["gamma"],
        noise_clip=case["noise_clip"],
    )
    for critic in critics:
        (actions,) = critic.actions
        assert np.all(np.abs(actions) <= 1.0)
        np.testing.assert_array_equal(actions, _smoothed(case))


def _hand_case(noise: float) -> Case:
    """One transition, π′ ≡ 0.9, Q′_1(s, a) = 10a, Q′_2(s, a) = 20a + 1, r = 1, γ = ½, c = ½."""
    return {
        "reward": np.array([1.0]),
        "next_state": np.zeros((1, 2)),
        "terminated": np.array([False]),
        "noise": np.array([[noise]]),
        "gamma": 0.5,
        "noise_clip": 0.5,
    }


@verifies
@pytest.mark.parametrize("td3_critic_target", implementations(NAME))
@pytest.mark.parametrize(
    ("noise", "expected"),
    [
        (0.4, 6.0),  # ã = clip(0.9 + 0.4, −1, 1) = 1: min(10, 21) = 10, y = 1 + ½·10
        (0.7, 6.0),  # the noise is clipped to ½ first: ã = clip(1.4, −1, 1) = 1 again
        (-0.3, 4.0),  # ã = 0.6: min(6, 13) = 6, y = 1 + ½·6
        (-2.0, 3.0),  # ε clipped to −½: ã = 0.4, min(4, 9) = 4, y = 1 + ½·4
    ],
)
def test_worked_example(td3_critic_target: Implementation, noise: float, expected: float) -> None:
    """A transition worked by hand: the noise clip, the action clip and the min over two critics."""
    case = _hand_case(noise)
    if td3_critic_target.library == "numpy":
        y = reference.td3_critic_target(
            case["reward"],
            case["next_state"],
            case["terminated"],
            case["noise"],
            target_actor=lambda s: np.full((len(s), 1), 0.9),
            target_critics=[lambda s, a: 10 * a[:, 0], lambda s, a: 20 * a[:, 0] + 1],
            gamma=0.5,
            noise_clip=0.5,
        )
        assert close(y, [expected], "float64")
        return
    import torch

    from rlverify import torch as rlt

    dtype = getattr(torch, td3_critic_target.dtype)
    y_t = rlt.td3_critic_target(
        torch.tensor(case["reward"], dtype=dtype),
        torch.tensor(case["next_state"], dtype=dtype),
        torch.tensor(case["terminated"]),
        torch.tensor(case["noise"], dtype=dtype),
        target_actor=lambda s: torch.full((len(s), 1), 0.9, dtype=dtype),
        target_critics=[lambda s, a: 10 * a, lambda s, a: 20 * a[:, 0] + 1],
        gamma=0.5,
        noise_clip=0.5,
    )
    assert close(y_t.numpy(), [expected], td3_critic_target.dtype)


@verifies
@needs_torch
@given(case=td3_target_cases())
def test_torch_computes_the_target_without_gradient(case: Case) -> None:
    """The target carries no gradient and leaves every network's .grad as it was: it is a
    regression target, made under no_grad."""
    from rlverify.registry import get_equation

    args, kwargs = get_equation(NAME).arguments(case, "torch", "float32")
    for tensor in args:
        if tensor.is_floating_point():
            tensor.requires_grad_(True)
    y = get_equation(NAME).torch(*args, **kwargs)
    assert not y.requires_grad
    networks = [kwargs["target_actor"], *kwargs["target_critics"]]
    assert all(p.grad is None for network in networks for p in network.parameters())


@verifies
@pytest.mark.parametrize("td3_critic_target", implementations(NAME))
@pytest.mark.parametrize(
    ("noise_clip", "pattern"),
    [
        (-0.1, r"^noise_clip must be >= 0, got -0\.1$"),
        (math.nan, r"^noise_clip must be finite, got nan$"),
        (math.inf, r"^noise_clip must be finite, got inf$"),
        (True, r"^noise_clip must be a finite real number, got True$"),
    ],
)
def test_rejects_a_noise_clip_that_is_not_a_bound(
    td3_critic_target: Implementation, noise_clip: object, pattern: str
) -> None:
    """c must be a finite number ≥ 0; the error names ``noise_clip`` and the value."""
    case = {**_hand_case(0.0), "target_actor": _ONE_ACTOR, "target_critics": [_ONE_CRITIC]}
    with pytest.raises(ValueError, match=pattern):
        td3_critic_target({**case, "noise_clip": noise_clip})


@verifies
@pytest.mark.parametrize("td3_critic_target", implementations(NAME))
@given(case=td3_target_cases())
def test_rejects_critics_that_are_not_a_nonempty_sequence(
    td3_critic_target: Implementation, case: Case
) -> None:
    """No critic at all, or one critic not in a sequence, is refused naming ``target_critics``."""
    with pytest.raises(ValueError, match=r"^target_critics is empty; give one critic or more$"):
        td3_critic_target({**case, "target_critics": []})
    with pytest.raises(TypeError, match=r"^target_critics must be a sequence of critics, got "):
        td3_critic_target({**case, "target_critics": case["target_critics"][0]})


@verifies
@pytest.mark.parametrize("td3_critic_target", implementations(NAME))
@given(case=td3_target_cases())
def test_rejects_noise_that_does_not_fit_the_actions(
    td3_critic_target: Implementation, case: Case
) -> None:
    """Noise of another action dimension than π′'s actions is refused, naming ``noise`` and both
    shapes (a [B, 1] noise on [B, A] actions would broadcast)."""
    wider = np.concatenate([case["noise"], case["noise"][:, :1]], axis=1)
    with pytest.raises(ValueError, match=r"^noise has shape \(\d+, \d+\) but target_actor returns"):
        td3_critic_target({**case, "noise": wider})


@verifies
@pytest.mark.parametrize("td3_critic_target", implementations(NAME))
@given(case=td3_target_cases())
def test_every_bad_argument_is_named(td3_critic_target: Implementation, case: Case) -> None:
    """Any array argument of the wrong rank, of the wrong batch length, not finite (reference) or
    not a tensor (torch) is refused with an error that names that argument."""
    assert_bad_arguments_are_named(
        NAME, td3_critic_target, case, batch=("reward", "next_state", "terminated", "noise")
    )


def _mlp_params(sizes: list[int], state_features: int | None, tanh: bool) -> Any:
    from rlverify.registry import MLPParams

    weights = tuple(np.full((o, i), 0.1) for i, o in itertools.pairwise(sizes))
    biases = tuple(np.zeros(o) for o in sizes[1:])
    return MLPParams(weights, biases, "tanh", "tanh" if tanh else "identity", state_features)


_ONE_ACTOR = _mlp_params([2, 1], None, tanh=True)
_ONE_CRITIC = _mlp_params([3, 1], 2, tanh=False)


def _call_hand_case(backend: Backendish, **changes: Any) -> Any:
    """:func:`td3_critic_target` on ``_hand_case(0.4)`` (three transitions of it, π′ ≡ 0.9,
    Q′(s, a) = 10a twice, γ = ½, c = ½), with ``changes`` to its keyword arguments; the networks in
    ``changes`` are given as functions of NumPy arrays and wrapped for torch."""
    case = _hand_case(0.4)
    keys = ("reward", "next_state", "terminated", "noise")
    arrays = {key: np.repeat(case[key], 3, axis=0) for key in keys}
    keywords: dict[str, Any] = {
        "target_actor": lambda s: np.full((len(s), 1), 0.9),
        "target_critics": [lambda s, a: 10 * a[:, 0], lambda s, a: 10 * a[:, 0]],
        "gamma": 0.5,
        "noise_clip": 0.5,
        **changes,
    }
    library, dtype_name = library_and_dtype(backend)
    if library == "numpy":
        return reference.td3_critic_target(*arrays.values(), **keywords)
    import torch

    from rlverify import torch as rlt

    dtype = getattr(torch, dtype_name)
    actor = keywords["target_actor"]
    keywords["target_actor"] = lambda s: torch.tensor(actor(s.numpy()), dtype=dtype)

    def wrap(critic: Any) -> Any:
        return lambda s, a: torch.tensor(critic(s.numpy(), a.numpy()), dtype=dtype)

    critics = keywords["target_critics"]
    if type(critics) is list:  # a plain list; other collections are passed on as they are
        keywords["target_critics"] = [wrap(critic) for critic in critics]
    tensors = [
        torch.tensor(value) if value.dtype == bool else torch.tensor(value, dtype=dtype)
        for value in arrays.values()
    ]
    return rlt.td3_critic_target(*tensors, **keywords)


@verifies
@pytest.mark.parametrize("td3_critic_target", implementations(NAME))
def test_bad_gamma_and_misbehaving_networks_are_named(td3_critic_target: Implementation) -> None:
    """γ outside [0, 1], a target actor that loses the batch, and the second of two target critics
    returning [B, 2] (or, in the reference, values that are not finite or not real numbers) are each
    refused, naming the argument (``target_critics[1]``: which critic)."""
    y = _call_hand_case(td3_critic_target)
    assert close(
        np.asarray(y), [6.0, 6.0, 6.0], td3_critic_target.dtype
    )  # the good call: y = 1 + ½·10
    for gamma in (1.5, -0.25):
        with pytest.raises(ValueError, match=rf"^gamma must be in \[0, 1\], got {gamma}$"):
            _call_hand_case(td3_critic_target, gamma=gamma)
    with pytest.raises(ValueError, match=r"^target_actor must map states .*returned shape \(1,\)$"):
        _call_hand_case(td3_critic_target, target_actor=lambda s: np.full(1, 0.9))
    wide: Any = lambda s, a: np.concatenate([a, a], axis=1)  # noqa: E731 ([B, 2], not [B])
    critics = [lambda s, a: 10 * a[:, 0], wide]
    with pytest.raises(ValueError, match=r"^target_critics\[1\] must return values of shape \[B\]"):
        _call_hand_case(td3_critic_target, target_critics=critics)
    if (
        td3_critic_target.library == "numpy"
    ):  # the reference also refuses values that are not finite, by name
        with pytest.raises(ValueError, match=r"^target_actor\(states\) must be finite"):
            _call_hand_case(td3_critic_target, target_actor=lambda s: np.full((len(s), 1), np.nan))
        critics = [lambda s, a: 10 * a[:, 0], lambda s, a: np.full(len(s), np.inf)]
        with pytest.raises(
            ValueError, match=r"^target_critics\[1\]\(states, actions\) must be finite"
        ):
            _call_hand_case(td3_critic_target, target_critics=critics)
        # ... and values that are not real numbers: a mask is not a Q-value
        critics = [lambda s, a: 10 * a[:, 0], lambda s, a: a[:, 0] > 0]
        with pytest.raises(
            ValueError,
            match=r"^target_critics\[1\]\(states, actions\) must hold real numbers, got dtype bool",
        ):
            _call_hand_case(td3_critic_target, target_critics=critics)


class _CallableCritics(list[Any]):
    """A list of critics that can also be called, as one critic (the first one) would be."""

    def __call__(self, states: Any, actions: Any) -> Any:
        return self[0](states, actions)


@verifies
@pytest.mark.parametrize("td3_critic_target", implementations(NAME))
def test_only_an_ordered_collection_that_is_not_itself_a_critic_is_taken_as_the_critics(
    td3_critic_target: Implementation,
) -> None:
    """``target_critics`` must be a sequence and not callable: a set or a generator of critics (no
    order, or read once) is refused, and so is anything callable, even a sequence, since a critic
    given alone must never be mistaken for a list of critics. The error names the type given."""
    critic: Any = lambda s, a: 10 * a[:, 0]  # noqa: E731
    for critics, kind in [({critic}, "set"), ((c for c in [critic]), "generator")]:
        pattern = rf"^target_critics must be a sequence of critics, got {kind}$"
        with pytest.raises(TypeError, match=pattern):
            _call_hand_case(td3_critic_target, target_critics=critics)
    with pytest.raises(
        TypeError, match=r"^target_critics must be a sequence of critics, got _CallableCritics$"
    ):
        _call_hand_case(td3_critic_target, target_critics=_CallableCritics([critic]))
