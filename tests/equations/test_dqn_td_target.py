"""Tests of the DQN target y = r + γ(1 − d) max_a' Q(s', a'; θ⁻)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from rlverify import reference
from rlverify.registry import Case
from rlverify.testing.strategies import dqn_target_cases, floats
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

NAME = "dqn_td_target"
verifies = pytest.mark.verifies(NAME)


@verifies
@pytest.mark.parametrize("dtype", TORCH_DTYPES)
def test_torch_matches_reference(dtype: str) -> None:
    """The torch implementation agrees with the NumPy reference on every drawn case.

    Both compute the same formula; the tolerance is a few ulps of |r| + |max Q|.
    """
    assert_cross_check(NAME, dtype)  # type: ignore[arg-type]


@verifies
@pytest.mark.parametrize("dqn_td_target", implementations(NAME))
@given(case=dqn_target_cases())
def test_terminated_target_is_the_reward(dqn_td_target: Implementation, case: Case) -> None:
    """A terminated transition's target is exactly its reward.

    With d = 1 the bootstrap term γ(1 − d) max Q vanishes, whatever the next-state values are.
    """
    case = {**case, "terminated": np.ones_like(case["terminated"])}
    (y,) = dqn_td_target(case)
    np.testing.assert_array_equal(y, case["reward"])


@verifies
@pytest.mark.parametrize("dqn_td_target", implementations(NAME))
@given(case=dqn_target_cases())
def test_zero_discount_target_is_the_reward(dqn_td_target: Implementation, case: Case) -> None:
    """With γ = 0 the target is the reward, terminated or not.

    The whole bootstrap term is multiplied by γ.
    """
    (y,) = dqn_td_target({**case, "gamma": 0.0})
    np.testing.assert_array_equal(y, case["reward"])


@verifies
@pytest.mark.parametrize("dqn_td_target", implementations(NAME))
@given(case=dqn_target_cases())
def test_truncated_transition_bootstraps(dqn_td_target: Implementation, case: Case) -> None:
    """A transition that did not terminate (for instance one cut by a time limit) bootstraps:
    y − r = γ max_a' Q(s', a').

    Only ``terminated`` enters the formula; truncation is not termination, so it keeps the
    bootstrap term in full.
    """
    case = {**case, "terminated": np.zeros_like(case["terminated"])}
    (y,) = dqn_td_target(case)
    bootstrap = case["gamma"] * case["next_q_values"].max(axis=1)
    assert close(
        y, case["reward"] + bootstrap, dqn_td_target.dtype, np.abs(case["next_q_values"]).max() + 10
    )


@verifies
@pytest.mark.parametrize("dqn_td_target", implementations(NAME))
@given(case=dqn_target_cases(), data=st.data())
def test_invariant_to_permuting_actions(
    dqn_td_target: Implementation, case: Case, data: st.DataObject
) -> None:
    """Reordering the action axis leaves the target unchanged.

    max_a' is a maximum over a set: it does not depend on the order of the actions.
    """
    A = case["next_q_values"].shape[1]
    order = data.draw(st.permutations(range(A)))
    (y,) = dqn_td_target(case)
    (y_permuted,) = dqn_td_target({**case, "next_q_values": case["next_q_values"][:, order]})
    np.testing.assert_array_equal(y, y_permuted)


@verifies
@pytest.mark.parametrize("dqn_td_target", implementations(NAME))
@given(case=dqn_target_cases(), data=st.data())
def test_rows_are_independent(
    dqn_td_target: Implementation, case: Case, data: st.DataObject
) -> None:
    """Permuting the batch permutes the targets the same way.

    Each y_i depends only on transition i: the maximum runs over actions, never over the batch.
    """
    B = case["reward"].shape[0]
    order = np.array(data.draw(st.permutations(range(B))), dtype=np.int64)
    permuted = {
        **case,
        "reward": case["reward"][order],
        "next_q_values": case["next_q_values"][order],
        "terminated": case["terminated"][order],
    }
    (y,) = dqn_td_target(case)
    (y_permuted,) = dqn_td_target(permuted)
    np.testing.assert_array_equal(y[order], y_permuted)


@verifies
@pytest.mark.parametrize("dqn_td_target", implementations(NAME))
@given(case=dqn_target_cases(), data=st.data())
def test_monotone_in_next_state_values(
    dqn_td_target: Implementation, case: Case, data: st.DataObject
) -> None:
    """Raising any next-state value never lowers a target.

    The max is non-decreasing in each argument and γ(1 − d) ≥ 0.
    """
    B, A = case["next_q_values"].shape
    raise_by = data.draw(floats(0.0, 50.0))
    i, a = data.draw(st.integers(0, B - 1)), data.draw(st.integers(0, A - 1))
    higher = case["next_q_values"].copy()
    higher[i, a] += raise_by
    (y,) = dqn_td_target(case)
    (y_higher,) = dqn_td_target({**case, "next_q_values": higher})
    assert np.all(y_higher >= y)


@verifies
@pytest.mark.parametrize("dqn_td_target", implementations(NAME))
def test_worked_example(dqn_td_target: Implementation) -> None:
    """On a hand-computed batch: y = [1 + 0.5·3, 2 (terminal), −1 + 0.5·(−2)] = [2.5, 2, −2].

    The maximum of each row is 3, 5 and −2; the second transition is terminal.
    """
    case: Case = {
        "reward": np.array([1.0, 2.0, -1.0]),
        "next_q_values": np.array([[3.0, -1.0], [5.0, 4.0], [-3.0, -2.0]]),
        "terminated": np.array([False, True, False]),
        "gamma": 0.5,
    }
    (y,) = dqn_td_target(case)
    np.testing.assert_array_equal(y, [2.5, 2.0, -2.0])


@verifies
@needs_torch
@pytest.mark.parametrize("dtype", ["float32", "float64"])
def test_torch_target_keeps_dtype_and_carries_no_gradient(dtype: str) -> None:
    """The torch target keeps the input dtype and is cut from the graph.

    A regression target is a constant for the loss: gradient must not flow back into θ⁻.
    """
    import torch

    from rlverify.torch import dqn_td_target

    q = torch.randn(4, 3, dtype=getattr(torch, dtype), requires_grad=True)
    r = torch.randn(4, dtype=getattr(torch, dtype))
    y = dqn_td_target(r, q * 2, torch.tensor([False, True, False, False]), gamma=0.9)
    assert y.dtype == getattr(torch, dtype)
    assert y.shape == (4,)
    assert not y.requires_grad


@verifies
@needs_torch
def test_torch_terminal_target_ignores_non_finite_next_values() -> None:
    """A terminated transition's target is r even when its next-state values are inf or NaN.

    The bootstrap term is dropped, not multiplied by zero (0 · inf would be NaN).
    """
    import torch

    from rlverify.torch import dqn_td_target

    q = torch.tensor([[float("inf"), 0.0], [float("nan"), 1.0]])
    y = dqn_td_target(torch.tensor([1.0, 2.0]), q, torch.tensor([True, True]), gamma=0.99)
    assert torch.equal(y, torch.tensor([1.0, 2.0]))


# --- bad input --------------------------------------------------------------------------------


def _good() -> dict[str, np.ndarray]:
    return {
        "reward": np.zeros(3),
        "next_q_values": np.zeros((3, 2)),
        "terminated": np.zeros(3, dtype=bool),
    }


@verifies
@pytest.mark.parametrize("dqn_td_target", implementations(NAME))
@pytest.mark.parametrize("gamma", [-0.1, 1.5, float("nan"), True, "0.9"])
def test_rejects_gamma_outside_unit_interval(dqn_td_target: Implementation, gamma: object) -> None:
    """γ outside [0, 1] (or not a number) is refused with a message naming γ and its value."""
    with pytest.raises(ValueError, match=r"gamma .*" + (r"nan" if gamma != gamma else "")):
        dqn_td_target({**_good(), "gamma": gamma})


@verifies
@pytest.mark.parametrize("dqn_td_target", implementations(NAME))
@pytest.mark.parametrize(
    ("argument", "value", "pattern"),
    [
        ("reward", np.zeros((3, 1)), r"reward must have 1 dimension.*\(3, 1\)"),
        ("reward", np.zeros(4), r"batch sizes differ: reward \(4,\)"),
        ("next_q_values", np.zeros(3), r"next_q_values must have 2 dimension"),
        ("next_q_values", np.zeros((3, 0)), r"at least one action"),
        ("terminated", np.zeros(3), r"terminated must be (a )?boolean"),
        ("terminated", np.zeros((3, 1), dtype=bool), r"terminated must have 1 dimension"),
    ],
)
def test_rejects_shapes_that_do_not_fit(
    dqn_td_target: Implementation, argument: str, value: np.ndarray, pattern: str
) -> None:
    """Shapes that do not fit [B], [B, A], [B] are refused, naming the argument and the shape;
    a [B, 1] reward would otherwise broadcast the target to [B, B]."""
    with pytest.raises(ValueError, match=pattern):
        dqn_td_target({**_good(), argument: value, "gamma": 0.9})


@verifies
def test_reference_rejects_non_finite_values() -> None:
    """The reference refuses NaN and inf: the oracle never answers on undefined input."""
    with pytest.raises(ValueError, match="next_q_values must be finite"):
        reference.dqn_td_target(
            np.zeros(2), np.array([[np.inf, 0.0], [0.0, 0.0]]), np.zeros(2, bool), gamma=0.9
        )


@verifies
@pytest.mark.parametrize("dqn_td_target", implementations(NAME))
@given(case=dqn_target_cases())
def test_every_bad_argument_is_named(dqn_td_target: Implementation, case: Case) -> None:
    """Any argument of the wrong rank, of the wrong batch length, not finite (reference) or not a
    tensor (torch) is refused with an error that names that argument."""
    assert_bad_arguments_are_named(
        NAME, dqn_td_target, case, batch=("reward", "next_q_values", "terminated")
    )


@verifies
@needs_torch
def test_torch_rejects_integer_values() -> None:
    """Integer Q-values or rewards are refused, naming the argument and its dtype: a target must be
    floating point to carry a discounted value."""
    import torch

    from rlverify.torch import dqn_td_target

    done = torch.zeros(2, dtype=torch.bool)
    with pytest.raises(
        ValueError, match=r"^next_q_values must be a floating-point tensor, got dtype torch\.int64"
    ):
        dqn_td_target(torch.zeros(2), torch.zeros(2, 3, dtype=torch.int64), done, gamma=0.5)
    with pytest.raises(
        ValueError,
        match=r"^terminated must be a boolean tensor, got dtype torch\.float32; a 0/1 mask "
        r"converts with terminated\.bool\(\)$",
    ):
        dqn_td_target(torch.zeros(2), torch.zeros(2, 3), torch.zeros(2), gamma=0.5)


@verifies
def test_reference_takes_float32_and_integer_inputs_as_real_numbers() -> None:
    """float32, float16 and integer arrays are real numbers to the reference, computed in float64:
    the same target as from the same values in float64."""
    reward, q = np.array([1.0, -2.0]), np.array([[0.0, 3.0], [2.0, -1.0]])
    done = np.array([False, True])
    expected = reference.dqn_td_target(reward, q, done, gamma=0.5)
    for dtype in (np.float32, np.float16, np.int64):  # the values are exact in each
        got = reference.dqn_td_target(reward.astype(dtype), q.astype(dtype), done, gamma=0.5)
        assert got.dtype == np.float64
        np.testing.assert_array_equal(got, expected)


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
        rlt.dqn_td_target(
            torch.zeros(B), meta_tensor((B, A)), torch.zeros(B, dtype=torch.bool), gamma=0.9
        )
    assert "reward on cpu, terminated on cpu, next_q_values on meta" in str(error.value)
