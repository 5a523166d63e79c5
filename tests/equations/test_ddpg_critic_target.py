"""Tests of the DDPG critic target y = r + γ(1 − d) Q'(s', π'(s'))."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from hypothesis import given

from rlverify import reference
from rlverify.registry import Case
from rlverify.testing.strategies import ddpg_target_cases
from tests.helpers import (
    BACKENDS,
    TORCH_DTYPES,
    Backendish,
    Implementation,
    assert_bad_arguments_are_named,
    assert_cross_check,
    close,
    implementations,
    library_and_dtype,
    meta_tensor,
    needs_torch,
)

NAME = "ddpg_critic_target"
verifies = pytest.mark.verifies(NAME)


@verifies
@pytest.mark.parametrize("dtype", TORCH_DTYPES)
def test_torch_matches_reference(dtype: str) -> None:
    """The torch implementation agrees with the NumPy reference on random small target networks."""
    assert_cross_check(NAME, dtype)  # type: ignore[arg-type]


@verifies
@pytest.mark.parametrize("ddpg_critic_target", implementations(NAME))
@given(case=ddpg_target_cases())
def test_terminated_target_is_the_reward(ddpg_critic_target: Implementation, case: Case) -> None:
    """A terminated transition's target is exactly its reward: (1 − d) = 0 removes Q'."""
    (y,) = ddpg_critic_target({**case, "terminated": np.ones_like(case["terminated"])})
    np.testing.assert_array_equal(y, case["reward"])


@verifies
@pytest.mark.parametrize("ddpg_critic_target", implementations(NAME))
@given(case=ddpg_target_cases())
def test_zero_discount_target_is_the_reward(ddpg_critic_target: Implementation, case: Case) -> None:
    """With γ = 0 the target is the reward: the whole bootstrap term is multiplied by γ."""
    (y,) = ddpg_critic_target({**case, "gamma": 0.0})
    np.testing.assert_array_equal(y, case["reward"])


@verifies
@pytest.mark.parametrize("ddpg_critic_target", implementations(NAME))
@given(case=ddpg_target_cases())
def test_bootstrap_is_the_target_critic_at_the_target_actors_action(
    ddpg_critic_target: Implementation, case: Case
) -> None:
    """For a live transition, y − r = γ Q'(s', π'(s')): the target critic scores the action the
    target actor takes in the next state (not the stored action, not the online actor's).

    Computed here from the two target networks of the reference, evaluated by hand.
    """
    case = {**case, "terminated": np.zeros_like(case["terminated"])}
    (y,) = ddpg_critic_target(case)
    actor = case["target_actor"].numpy_actor()
    critic = case["target_critic"].numpy_critic()
    next_action = actor(case["next_state"])
    expected = case["reward"] + case["gamma"] * critic(case["next_state"], next_action)
    scale = 10.0 + case["target_critic"].magnitude() * case["target_actor"].magnitude()
    assert close(y, expected, ddpg_critic_target.dtype, scale, ulps=16)


class _Spy:
    """A target network that records what it was called with."""

    def __init__(self, fn: Any) -> None:
        self.fn = fn
        self.calls: list[tuple[Any, ...]] = []

    def __call__(self, *args: Any) -> Any:
        self.calls.append(args)
        return self.fn(*args)


@verifies
def test_reference_passes_the_target_actors_action_to_the_target_critic() -> None:
    """The reference calls π' on s' and Q' on (s', π'(s')), exactly once each."""
    next_state = np.array([[1.0, 2.0], [3.0, 4.0]])
    actor = _Spy(lambda s: s[:, :1] * 10.0)
    critic = _Spy(lambda s, a: a[:, 0] + s[:, 1])
    y = reference.ddpg_critic_target(
        np.zeros(2),
        next_state,
        np.zeros(2, bool),
        target_actor=actor,
        target_critic=critic,
        gamma=1.0,
    )
    assert len(actor.calls) == 1 and len(critic.calls) == 1
    np.testing.assert_array_equal(critic.calls[0][1], [[10.0], [30.0]])
    np.testing.assert_array_equal(y, [12.0, 34.0])


@verifies
@needs_torch
def test_torch_passes_the_target_actors_action_and_builds_no_graph() -> None:
    """The torch target calls π' on s' and Q' on (s', π'(s')) without gradient: the target networks'
    parameters receive nothing, and y is a constant."""
    import torch

    from rlverify.torch import ddpg_critic_target

    actor_net = torch.nn.Linear(2, 1)
    critic_net = torch.nn.Linear(3, 1)
    actor = _Spy(actor_net)
    critic = _Spy(lambda s, a: critic_net(torch.cat([s, a], dim=1)))
    next_state = torch.randn(5, 2)
    y = ddpg_critic_target(
        torch.randn(5),
        next_state,
        torch.zeros(5, dtype=torch.bool),
        target_actor=actor,
        target_critic=critic,
        gamma=0.9,
    )
    assert not y.requires_grad
    assert torch.equal(critic.calls[0][1], actor_net(next_state).detach())
    assert y.shape == (5,)


@verifies
@pytest.mark.parametrize("ddpg_critic_target", implementations(NAME))
@given(case=ddpg_target_cases())
def test_column_and_flat_critic_outputs_give_the_same_target(
    ddpg_critic_target: Implementation, case: Case
) -> None:
    """A critic returning [B, 1] and one returning [B] give the same [B] target.

    The [B, 1] output is squeezed, never broadcast against the [B] reward into [B, B].
    """
    from rlverify.registry import get_equation

    equation = get_equation(NAME)
    library, dtype = ddpg_critic_target.library, ddpg_critic_target.dtype
    args, kwargs = equation.arguments(case, library, dtype)  # type: ignore[arg-type]
    column = kwargs["target_critic"]
    impl = ddpg_critic_target.function
    flat = impl(*args, **{**kwargs, "target_critic": lambda s, a: column(s, a).reshape(-1)})
    col = impl(*args, **{**kwargs, "target_critic": lambda s, a: column(s, a).reshape(-1, 1)})
    np.testing.assert_array_equal(np.asarray(flat.tolist()), np.asarray(col.tolist()))
    assert np.shape(flat.tolist()) == (len(case["reward"]),)


def _target_of_three(backend: Backendish, *, target_actor: Any, target_critic: Any) -> Any:
    """The backend's ddpg_critic_target on three zero rewards from two-feature states (γ = 0.9),
    with the given networks."""
    from rlverify.registry import get_equation

    library, dtype = library_and_dtype(backend)
    impl = get_equation(NAME).implementation(library)  # type: ignore[arg-type]
    if library == "torch":
        import torch

        tensor: Any = lambda x: torch.tensor(x, dtype=getattr(torch, dtype))  # noqa: E731
        done: Any = torch.zeros(3, dtype=torch.bool)
    else:
        tensor = np.asarray
        done = np.zeros(3, dtype=bool)
    return impl(
        tensor(np.zeros(3)),
        tensor(np.ones((3, 2))),
        done,
        target_actor=target_actor,
        target_critic=target_critic,
        gamma=0.9,
    )


@verifies
@pytest.mark.parametrize("ddpg_critic_target", implementations(NAME))
def test_rejects_a_critic_output_that_is_not_one_value_per_transition(
    ddpg_critic_target: Implementation,
) -> None:
    """A critic returning [B, B] (the classic broadcast accident) or [B, 2] is refused, naming the
    critic and its output shape."""
    for bad in [lambda s, a: a @ a.T, lambda s, a: s[:, :2]]:
        with pytest.raises(ValueError, match=r"target_critic must return values of shape \[B\]"):
            _target_of_three(ddpg_critic_target, target_actor=lambda s: s[:, :1], target_critic=bad)


@verifies
@pytest.mark.parametrize("ddpg_critic_target", implementations(NAME))
def test_rejects_mismatched_batches_and_bad_gamma(ddpg_critic_target: Implementation) -> None:
    """A next-state batch of another size, or γ outside [0, 1], is refused by name."""
    from rlverify.registry import MLPParams

    actor = MLPParams((np.ones((1, 2)),), (np.zeros(1),))
    critic = MLPParams((np.ones((1, 3)),), (np.zeros(1),), state_features=2)
    good: Case = {
        "reward": np.zeros(3),
        "next_state": np.zeros((3, 2)),
        "terminated": np.zeros(3, bool),
        "target_actor": actor,
        "target_critic": critic,
        "gamma": 0.9,
    }
    with pytest.raises(ValueError, match=r"batch sizes differ: reward \(3,\), next_state \(4, 2\)"):
        ddpg_critic_target({**good, "next_state": np.zeros((4, 2))})
    with pytest.raises(ValueError, match=r"gamma must be in \[0, 1\], got -1"):
        ddpg_critic_target({**good, "gamma": -1})


@verifies
@pytest.mark.parametrize("ddpg_critic_target", implementations(NAME))
@given(case=ddpg_target_cases())
def test_every_bad_argument_is_named(ddpg_critic_target: Implementation, case: Case) -> None:
    """Any argument of the wrong rank, of the wrong batch length, not finite (reference) or not a
    tensor (torch) is refused with an error that names that argument."""
    assert_bad_arguments_are_named(
        NAME, ddpg_critic_target, case, batch=("reward", "next_state", "terminated")
    )


@verifies
@pytest.mark.parametrize("ddpg_critic_target", implementations(NAME))
def test_rejects_a_target_actor_that_loses_the_batch(ddpg_critic_target: Implementation) -> None:
    """A target actor returning one action for the whole batch, or [B] instead of [B, A], is
    refused, naming the target actor and the shape it returned."""
    for bad, shape in [(lambda s: s[0], r"\(2,\)"), (lambda s: s[:, 0], r"\(3,\)")]:
        with pytest.raises(
            ValueError, match=r"^target_actor must map states .*returned shape " + shape
        ):
            _target_of_three(
                ddpg_critic_target, target_actor=bad, target_critic=lambda s, a: a[:, 0]
            )


@verifies
@pytest.mark.parametrize(
    ("backend", "kind"),
    [
        pytest.param(backend.values[0], kind, marks=backend.marks, id=f"{backend.id}-{kind}")
        for backend in BACKENDS
        for kind in ("bool", "complex", "str")
        if kind != "str" or backend.id == "reference"  # a torch tensor holds no strings
    ],
)
def test_rejects_networks_whose_output_is_not_real_numbers(
    backend: tuple[str, str], kind: str
) -> None:
    """A target actor or critic whose output holds booleans, complex numbers or (reference) strings
    is refused by name: casting it to float would take a mask as Q-values, or drop an imaginary
    part with only a warning."""
    library = backend[0]
    if library == "torch":
        import torch

        convert: Any = lambda x: x.to(getattr(torch, kind if kind == "bool" else "complex64"))  # noqa: E731
    else:
        convert = lambda x: np.asarray(x).astype(kind)  # noqa: E731
    actor: Any = lambda s: s[:, :1]  # noqa: E731
    critic: Any = lambda s, a: a[:, 0]  # noqa: E731
    message = r"must (hold real numbers|return a floating-point tensor), got dtype"
    with pytest.raises(ValueError, match=r"^target_actor(\(states\))? " + message):
        _target_of_three(backend, target_actor=lambda s: convert(actor(s)), target_critic=critic)
    with pytest.raises(ValueError, match=r"^target_critic(\(states, actions\))? " + message):
        _target_of_three(
            backend, target_actor=actor, target_critic=lambda s, a: convert(critic(s, a))
        )


@verifies
@needs_torch
def test_torch_rejects_networks_that_return_something_other_than_a_tensor() -> None:
    """A target actor or critic that returns a NumPy array is refused by name: its values would
    leave the graph and the device unnoticed."""
    import torch

    from rlverify.torch import ddpg_critic_target

    args = (torch.zeros(2), torch.zeros(2, 1), torch.zeros(2, dtype=torch.bool))
    as_array: Any = lambda t: t.numpy()  # noqa: E731 (deliberately the wrong return type)
    with pytest.raises(TypeError, match=r"^target_actor must return a torch\.Tensor, got ndarray"):
        ddpg_critic_target(
            *args, target_actor=as_array, target_critic=lambda s, a: a[:, 0], gamma=0.5
        )
    with pytest.raises(TypeError, match=r"^target_critic must return a torch\.Tensor, got ndarray"):
        ddpg_critic_target(
            *args, target_actor=lambda s: s, target_critic=lambda s, a: as_array(a), gamma=0.5
        )


# --- edge cases (moved from tests/test_equation_edge_cases.py) ----------------------------------


@verifies
@needs_torch
def test_tensors_on_different_devices_are_named() -> None:
    """The meta device stands in for an accelerator: the error names each argument's device,
    where torch's own says only 'Tensor on device meta is not on the expected device cpu'."""
    import torch

    from rlverify import torch as rlt

    B = 3

    def never(*args: Any) -> Any:
        raise AssertionError("the networks are not called: the devices are refused first")

    with pytest.raises(ValueError, match=r"^tensors on different devices: ") as error:
        rlt.ddpg_critic_target(
            torch.zeros(B),
            meta_tensor((B, 4)),
            torch.zeros(B, dtype=torch.bool),
            target_actor=never,
            target_critic=never,
            gamma=0.9,
        )
    assert "next_state on meta" in str(error.value)
