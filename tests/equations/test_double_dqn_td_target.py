"""Tests of the Double DQN target y = r + γ(1 − d) Q(s', argmax_a' Q(s', a'; θ); θ⁻)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from rlverify.registry import Case
from rlverify.testing.strategies import double_dqn_target_cases
from tests.helpers import (
    TORCH_DTYPES,
    Implementation,
    assert_bad_arguments_are_named,
    assert_cross_check,
    close,
    implementations,
    meta_tensor,
    needs_torch,
    run,
)

NAME = "double_dqn_td_target"
verifies = pytest.mark.verifies(NAME)


@verifies
@pytest.mark.parametrize("dtype", TORCH_DTYPES)
def test_torch_matches_reference(dtype: str) -> None:
    """The torch implementation agrees with the NumPy reference on every drawn case.

    The argmax is exact (the drawn values are exact in both dtypes and ties go to the lowest index),
    so only the multiply-add rounds.
    """
    assert_cross_check(NAME, dtype)  # type: ignore[arg-type]


@pytest.mark.verifies(NAME, "dqn_td_target")
@pytest.mark.parametrize("double_dqn_td_target", implementations(NAME))
@given(case=double_dqn_target_cases())
def test_equals_dqn_target_when_online_is_target(
    double_dqn_td_target: Implementation, case: Case
) -> None:
    """When the online and target networks agree, Double DQN is DQN.

    Q(s', argmax_a' Q(s', a')) = max_a' Q(s', a') when one network both selects and evaluates.
    """
    q = case["next_q_target"]
    (double,) = double_dqn_td_target({**case, "next_q_online": q})
    dqn_case = {k: case[k] for k in ("reward", "terminated", "gamma")}
    (single,) = run("dqn_td_target", double_dqn_td_target, {**dqn_case, "next_q_values": q})
    np.testing.assert_array_equal(double, single)


@verifies
@pytest.mark.parametrize("double_dqn_td_target", implementations(NAME))
@given(case=double_dqn_target_cases(), data=st.data())
def test_online_network_selects_target_network_evaluates(
    double_dqn_td_target: Implementation, case: Case, data: st.DataObject
) -> None:
    """The target values the action that the *online* network ranks highest.

    Make action k the online network's unique best: the bootstrap term must then be
    γ Q(s', k; θ⁻), whatever the target network thinks of the other actions.
    """
    B, A = case["next_q_online"].shape
    k = np.array(data.draw(st.lists(st.integers(0, A - 1), min_size=B, max_size=B)))
    online = np.zeros((B, A))
    online[np.arange(B), k] = 1.0
    case = {**case, "next_q_online": online, "terminated": np.zeros(B, dtype=bool)}
    (y,) = double_dqn_td_target(case)
    expected = case["reward"] + case["gamma"] * case["next_q_target"][np.arange(B), k]
    assert close(y, expected, double_dqn_td_target.dtype, 110.0)


@pytest.mark.verifies(NAME, "dqn_td_target")
@pytest.mark.parametrize("double_dqn_td_target", implementations(NAME))
@given(case=double_dqn_target_cases())
def test_never_above_the_dqn_target(double_dqn_td_target: Implementation, case: Case) -> None:
    """Double DQN's target is at most DQN's: Q(s', a*; θ⁻) ≤ max_a' Q(s', a'; θ⁻) for any a*.

    That is the over-estimation the variant removes; with γ(1 − d) ≥ 0 the inequality carries
    over to the targets.
    """
    (double,) = double_dqn_td_target(case)
    dqn_case = {k: case[k] for k in ("reward", "terminated", "gamma")}
    (single,) = run(
        "dqn_td_target", double_dqn_td_target, {**dqn_case, "next_q_values": case["next_q_target"]}
    )
    assert np.all(double <= single)


@verifies
@pytest.mark.parametrize("double_dqn_td_target", implementations(NAME))
@given(case=double_dqn_target_cases())
def test_terminated_target_is_the_reward(double_dqn_td_target: Implementation, case: Case) -> None:
    """A terminated transition's target is exactly its reward: the factor (1 − d) is 0."""
    (y,) = double_dqn_td_target({**case, "terminated": np.ones_like(case["terminated"])})
    np.testing.assert_array_equal(y, case["reward"])


@verifies
@pytest.mark.parametrize("double_dqn_td_target", implementations(NAME))
@given(case=double_dqn_target_cases(), power=st.integers(-3, 3))
def test_online_values_matter_only_through_their_ranking(
    double_dqn_td_target: Implementation, case: Case, power: int
) -> None:
    """Rescaling the online values by a positive factor does not change the target.

    The online network only selects, through an argmax, and a positive factor keeps every ranking
    (a power of two keeps it exactly, ties included, in floating point).
    """
    scaled = case["next_q_online"] * 2.0**power
    (y,) = double_dqn_td_target(case)
    (y_scaled,) = double_dqn_td_target({**case, "next_q_online": scaled})
    np.testing.assert_array_equal(y, y_scaled)


@verifies
@pytest.mark.parametrize("double_dqn_td_target", implementations(NAME))
def test_worked_example(double_dqn_td_target: Implementation) -> None:
    """Online prefers action 1, target values it at 2: y = 1 + 0.5·2 = 2, not 1 + 0.5·10.

    DQN would have taken the target's own maximum, 10.
    """
    case: Case = {
        "reward": np.array([1.0]),
        "next_q_online": np.array([[0.0, 5.0]]),
        "next_q_target": np.array([[10.0, 2.0]]),
        "terminated": np.array([False]),
        "gamma": 0.5,
    }
    (y,) = double_dqn_td_target(case)
    np.testing.assert_array_equal(y, [2.0])


@verifies
@needs_torch
def test_torch_target_carries_no_gradient() -> None:
    """The torch target is cut from both networks' graphs: it is a constant for the loss."""
    import torch

    from rlverify.torch import double_dqn_td_target

    online = torch.randn(3, 2, requires_grad=True)
    target = torch.randn(3, 2, requires_grad=True)
    y = double_dqn_td_target(
        torch.zeros(3), online * 1, target * 1, torch.zeros(3, dtype=torch.bool), gamma=0.9
    )
    assert not y.requires_grad


@verifies
@pytest.mark.parametrize("double_dqn_td_target", implementations(NAME))
def test_rejects_online_and_target_of_different_shapes(
    double_dqn_td_target: Implementation,
) -> None:
    """Online and target values must cover the same actions: [B, A] both, or a ValueError naming
    both shapes."""
    case: Case = {
        "reward": np.zeros(2),
        "next_q_online": np.zeros((2, 3)),
        "next_q_target": np.zeros((2, 4)),
        "terminated": np.zeros(2, dtype=bool),
        "gamma": 0.9,
    }
    with pytest.raises(ValueError, match=r"next_q_online \(2, 3\), next_q_target \(2, 4\)"):
        double_dqn_td_target(case)


@verifies
@pytest.mark.parametrize("double_dqn_td_target", implementations(NAME))
def test_rejects_gamma_above_one(double_dqn_td_target: Implementation) -> None:
    """γ > 1 is refused, naming γ and its value."""
    case: Case = {
        "reward": np.zeros(1),
        "next_q_online": np.zeros((1, 2)),
        "next_q_target": np.zeros((1, 2)),
        "terminated": np.zeros(1, dtype=bool),
        "gamma": 1.01,
    }
    with pytest.raises(ValueError, match=r"gamma must be in \[0, 1\], got 1.01"):
        double_dqn_td_target(case)


@verifies
@pytest.mark.parametrize("double_dqn_td_target", implementations(NAME))
@given(case=double_dqn_target_cases())
def test_every_bad_argument_is_named(double_dqn_td_target: Implementation, case: Case) -> None:
    """Any argument of the wrong rank, of the wrong batch length, not finite (reference) or not a
    tensor (torch) is refused with an error that names that argument."""
    assert_bad_arguments_are_named(
        NAME,
        double_dqn_td_target,
        case,
        batch=("reward", "next_q_online", "next_q_target", "terminated"),
    )


# --- edge cases (moved from tests/test_equation_edge_cases.py) ----------------------------------


@verifies
@needs_torch
def test_tensors_on_different_devices_are_named() -> None:
    """The meta device stands in for an accelerator: the error names each argument's device,
    where torch's own says only 'Tensor on device meta is not on the expected device cpu'."""
    import torch

    from rlverify import torch as rlt

    B, A = 3, 2
    with pytest.raises(ValueError, match=r"^tensors on different devices: ") as error:
        rlt.double_dqn_td_target(
            torch.zeros(B),
            torch.zeros(B, A),
            meta_tensor((B, A)),
            torch.zeros(B, dtype=torch.bool),
            gamma=0.9,
        )
    assert "next_q_target on meta" in str(error.value)
