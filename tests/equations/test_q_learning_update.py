"""Tests of tabular Q-learning, Q(s, a) ← Q(s, a) + α(r + γ(1 − d) max_a' Q(s', a') − Q(s, a))."""

from __future__ import annotations

from unittest import mock

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from rlverify import reference
from rlverify.registry import Case
from rlverify.testing.strategies import float_arrays, floats, q_learning_cases, unit_interval
from tests.helpers import (
    TORCH_DTYPES,
    Implementation,
    assert_bad_arguments_are_named,
    assert_cross_check,
    close,
    implementations,
    needs_torch,
)

NAME = "q_learning_update"
verifies = pytest.mark.verifies(NAME)


def _single(case: Case, index: int = 0) -> Case:
    """The first transition of a case, as scalars."""
    one = dict(case)
    for key in ("state", "action", "reward", "next_state", "terminated"):
        one[key] = np.asarray(case[key]).reshape(-1)[index]
        one[key] = np.array(one[key])
    return one


@verifies
@pytest.mark.parametrize("dtype", TORCH_DTYPES)
def test_torch_matches_reference(dtype: str) -> None:
    """The torch implementation agrees with the NumPy reference, transitions applied in order."""
    assert_cross_check(NAME, dtype)  # type: ignore[arg-type]


@verifies
@needs_torch
@pytest.mark.parametrize("dtype", ["float16", "bfloat16"])
def test_torch_half_precision_table_takes_the_tensor_loop(dtype: str) -> None:
    """A half-precision table (which NumPy cannot view as bfloat16) is updated by the tensor loop,
    keeps its dtype, and gives the reference's table: the values are chosen so that every step is
    exact in 8 bits of mantissa (halves and quarters), so any difference is a wrong update."""
    import torch

    from rlverify.torch import q_learning_update

    table = np.array([[0.0, 1.0], [0.5, -1.0], [2.0, 0.25]])
    transitions = {
        "state": np.array([0, 1, 0, 2, 1]),
        "action": np.array([1, 0, 1, 0, 1]),
        "reward": np.array([1.0, -1.0, 0.5, 0.0, 1.0]),
        "next_state": np.array([1, 2, 0, 1, 2]),
        "terminated": np.array([False, False, True, False, False]),
    }
    expected = reference.q_learning_update(table, **transitions, alpha=0.5, gamma=0.5)
    half = getattr(torch, dtype)
    got = q_learning_update(
        torch.tensor(table, dtype=half),
        torch.from_numpy(transitions["state"]),
        torch.from_numpy(transitions["action"]),
        torch.tensor(transitions["reward"], dtype=half),
        torch.from_numpy(transitions["next_state"]),
        torch.from_numpy(transitions["terminated"]),
        alpha=0.5,
        gamma=0.5,
    )
    assert got.dtype == half
    np.testing.assert_array_equal(got.double().numpy(), expected)
    assert not np.array_equal(expected, table)


@verifies
@pytest.mark.parametrize("dtype", TORCH_DTYPES)
@given(case=q_learning_cases(max_states=4, max_transitions=24), values=st.sampled_from([0, 1, 2]))
def test_torch_host_loop_equals_the_tensor_loop(dtype: str, case: Case, values: int) -> None:
    """The CPU path (a NumPy loop that keeps each row's maximum) and the path for other devices
    (tensor operations) give the same table, bit for bit. Few states and few distinct values make
    writes into a row's maximum, ties and repeated entries common, where a stale maximum would show.
    """
    import torch

    from rlverify.registry import get_equation
    from rlverify.torch import q_learning as module

    if values:  # values from a small set: many ties, and maxima overwritten by smaller ones
        grid = np.linspace(-1.0, 1.0, values + 1)
        table = np.asarray(case["q_table"], dtype=np.float64)
        case = {**case, "q_table": grid[np.arange(table.size).reshape(table.shape) % grid.size]}
    args, kwargs = get_equation(NAME).arguments(case, "torch", dtype)  # type: ignore[arg-type]
    on_host = module.q_learning_update(*args, **kwargs)
    # The same call with the CPU path swapped for the tensor loop.
    with mock.patch.object(module, "_recurrence_on_host", module._recurrence_with_tensors):
        with_tensors = module.q_learning_update(*args, **kwargs)
    assert torch.equal(on_host, with_tensors)


@verifies
@pytest.mark.parametrize("q_learning_update", implementations(NAME))
@given(case=q_learning_cases())
def test_zero_learning_rate_leaves_the_table_unchanged(
    q_learning_update: Implementation, case: Case
) -> None:
    """With α = 0 the table does not move: every increment is α times a TD error."""
    (table,) = q_learning_update({**case, "alpha": 0.0})
    np.testing.assert_array_equal(table, case["q_table"])


@verifies
@pytest.mark.parametrize("q_learning_update", implementations(NAME))
@given(case=q_learning_cases())
def test_unit_learning_rate_writes_the_target(
    q_learning_update: Implementation, case: Case
) -> None:
    """With α = 1 the entry becomes the TD target r + γ(1 − d) max_a' Q(s', a').

    Q + 1·(y − Q) = y: the old value is forgotten.
    """
    one = _single(case)
    (table,) = q_learning_update({**one, "alpha": 1.0})
    Q = case["q_table"]
    s, a, s_next = int(one["state"]), int(one["action"]), int(one["next_state"])
    target = one["reward"] + one["gamma"] * (1.0 - bool(one["terminated"])) * Q[s_next].max()
    assert close(table[s, a], target, q_learning_update.dtype, 20.0)


@verifies
@pytest.mark.parametrize("q_learning_update", implementations(NAME))
@given(case=q_learning_cases())
def test_only_the_visited_entry_changes(q_learning_update: Implementation, case: Case) -> None:
    """One transition changes Q(s, a) and no other entry of the table."""
    one = _single(case)
    (table,) = q_learning_update(one)
    untouched = np.ones(case["q_table"].shape, dtype=bool)
    untouched[int(one["state"]), int(one["action"])] = False
    np.testing.assert_array_equal(table[untouched], case["q_table"][untouched])


@verifies
@pytest.mark.parametrize("q_learning_update", implementations(NAME))
@given(case=q_learning_cases())
def test_a_bellman_fixed_point_is_left_unchanged(
    q_learning_update: Implementation, case: Case
) -> None:
    """If Q(s, a) already equals r + γ(1 − d) max_a' Q(s', a'), the update leaves it there.

    The TD error is zero, so is the increment. The reward is chosen to make the drawn table a fixed
    point for the drawn transition.
    """
    one = _single(case)
    Q = case["q_table"]
    s, a, s_next = int(one["state"]), int(one["action"]), int(one["next_state"])
    done = bool(one["terminated"])
    reward = Q[s, a] - one["gamma"] * (1.0 - done) * Q[s_next].max()
    # Rounded to float32 so that every q_learning_update sees the same reward; the fixed point then holds
    # to float32 precision.
    reward = float(np.float32(reward))
    (table,) = q_learning_update({**one, "reward": np.array(reward)})
    assert close(table, Q, "float32", 40.0)


@verifies
@pytest.mark.parametrize("q_learning_update", implementations(NAME))
@given(case=q_learning_cases())
def test_a_batch_is_the_same_as_one_transition_after_another(
    q_learning_update: Implementation, case: Case
) -> None:
    """Updating with N transitions at once equals N single updates in order.

    A later transition must see what an earlier one wrote (a simultaneous update would read the old
    table for all of them).
    """
    (batched,) = q_learning_update(case)
    table = case["q_table"]
    for i in range(np.size(case["state"])):
        (table,) = q_learning_update({**_single(case, i), "q_table": table})
    assert close(batched, table, q_learning_update.dtype, 100.0)


@verifies
@pytest.mark.parametrize("q_learning_update", implementations(NAME))
def test_second_transition_reads_the_first_ones_write(q_learning_update: Implementation) -> None:
    """Two transitions through the same entry: the second bootstraps from the value the first wrote.

    From a zero table with α = 1, γ = 0.5: (s=0, a=0, r=1, s'=1) writes Q(0,0) = 1; then
    (s=1, a=0, r=0, s'=0) writes Q(1,0) = 0.5 · max Q(0, ·) = 0.5. A simultaneous update gives 0.
    """
    case: Case = {
        "q_table": np.zeros((2, 1)),
        "state": np.array([0, 1]),
        "action": np.array([0, 0]),
        "reward": np.array([1.0, 0.0]),
        "next_state": np.array([1, 0]),
        "terminated": np.array([False, False]),
        "alpha": 1.0,
        "gamma": 0.5,
    }
    (table,) = q_learning_update(case)
    np.testing.assert_array_equal(table, [[1.0], [0.5]])


@st.composite
def deterministic_mdps(draw: st.DrawFn) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    S, A = draw(st.integers(1, 4)), draw(st.integers(1, 3))
    next_state = draw(hnp.arrays(np.int64, (S, A), elements=st.integers(0, S - 1)))
    reward = draw(float_arrays((S, A), -1.0, 1.0))
    terminal = draw(hnp.arrays(np.bool_, (S, A), elements=st.booleans()))
    gamma = draw(floats(0.0, 0.8))
    return next_state, reward, terminal, gamma


@verifies
@pytest.mark.parametrize("q_learning_update", implementations(NAME))
@given(mdp=deterministic_mdps(), alpha=st.sampled_from([1.0, 0.5]))
def test_repeated_sweeps_converge_to_the_value_iteration_fixed_point(
    q_learning_update: Implementation,
    mdp: tuple[np.ndarray, np.ndarray, np.ndarray, float],
    alpha: float,
) -> None:
    """Sweeping every (s, a) of a small deterministic MDP again and again converges to Q*.

    Q* is computed independently by value iteration, Q ← R + γ(1 − D) max_a' Q(S', a'), a
    γ-contraction. With α = 1 each sweep is an asynchronous value-iteration sweep; with α < 1 the
    error still shrinks geometrically in a deterministic MDP.
    """
    next_state, reward, terminal, gamma = mdp
    S, A = reward.shape
    q_star = np.zeros((S, A))
    for _ in range(400):
        q_star = reward + gamma * (1.0 - terminal) * q_star.max(axis=1)[next_state]
    states, actions = np.divmod(np.arange(S * A), A)
    sweep: Case = {
        "state": states,
        "action": actions,
        "reward": reward[states, actions],
        "next_state": next_state[states, actions],
        "terminated": terminal[states, actions],
        "alpha": alpha,
        "gamma": gamma,
    }
    table = np.zeros((S, A))
    for _ in range(300):
        (table,) = q_learning_update({**sweep, "q_table": table})
    np.testing.assert_allclose(
        table, q_star, atol=1e-4 if q_learning_update.dtype == "float32" else 1e-8
    )


@verifies
@pytest.mark.parametrize("q_learning_update", implementations(NAME))
@given(case=q_learning_cases())
def test_input_table_is_not_modified(q_learning_update: Implementation, case: Case) -> None:
    """The update returns a new table and leaves its input as it was."""
    from rlverify.registry import as_outputs, get_equation

    equation = get_equation(NAME)
    library, dtype = q_learning_update.library, q_learning_update.dtype
    args, kwargs = equation.arguments(case, library, dtype)  # type: ignore[arg-type]
    before = as_outputs(args[0])
    q_learning_update.function(*args, **kwargs)
    np.testing.assert_array_equal(as_outputs(args[0])[0], before[0])


# --- bad input --------------------------------------------------------------------------------


def _good() -> Case:
    return {
        "q_table": np.zeros((3, 2)),
        "state": np.array(0),
        "action": np.array(1),
        "reward": np.array(1.0),
        "next_state": np.array(2),
        "terminated": np.array(False),
        "alpha": 0.5,
        "gamma": 0.9,
    }


@verifies
@pytest.mark.parametrize("q_learning_update", implementations(NAME))
@pytest.mark.parametrize(
    ("changes", "error", "pattern"),
    [
        ({"alpha": 1.5}, ValueError, r"alpha must be in \[0, 1\], got 1.5"),
        ({"alpha": -0.5}, ValueError, r"alpha must be in \[0, 1\], got -0.5"),
        ({"gamma": 2.0}, ValueError, r"gamma must be in \[0, 1\], got 2.0"),
        (
            {"state": np.array(3)},
            IndexError,
            r"^state holds 3, outside the 3 states of q_table \(valid: 0\.\.2\)",
        ),
        (
            {"next_state": np.array(-1)},
            IndexError,
            r"next_state holds -1, outside the 3 states of q_table \(valid: 0\.\.2\)",
        ),
        ({"action": np.array(2)}, IndexError, r"action holds 2, outside the 2 actions"),
        ({"terminated": np.array(0.0)}, ValueError, r"terminated must be (a )?boolean"),
        ({"state": np.array(0.0)}, ValueError, r"state must (hold|be an) integer"),
        ({"reward": np.array([1.0, 2.0])}, ValueError, r"reward must have 0 dimension"),
        ({"q_table": np.zeros(3)}, ValueError, r"q_table must have 2 dimension"),
        (
            {"q_table": np.zeros((3, 0))},
            ValueError,
            r"q_table must have at least one state and one action, got shape \(3, 0\)",
        ),
        (
            {"state": np.zeros((1, 1), dtype=np.int64)},
            ValueError,
            r"state must be (a scalar or 1-D|0-d or 1-D), got shape \(1, 1\)",
        ),
    ],
)
def test_rejects_bad_input(
    q_learning_update: Implementation, changes: Case, error: type[Exception], pattern: str
) -> None:
    """α or γ outside [0, 1], states and actions outside the table, non-boolean ``terminated`` and
    mis-shaped arguments are refused, naming the argument and the value."""
    with pytest.raises(error, match=pattern):
        q_learning_update({**_good(), **changes})


@verifies
def test_reference_rejects_a_table_with_nan() -> None:
    """The reference refuses a table holding NaN: it never answers on undefined input."""
    table = np.zeros((2, 2))
    table[1, 1] = np.nan
    with pytest.raises(ValueError, match="q_table must be finite"):
        reference.q_learning_update(table, 0, 0, 1.0, 1, False, alpha=0.5, gamma=0.9)


@verifies
@given(alpha=unit_interval())
def test_reference_accepts_python_scalars(alpha: float) -> None:
    """The reference takes plain Python numbers for a single transition, as a textbook would."""
    table = reference.q_learning_update(
        np.zeros((2, 2)), 0, 1, 1.0, 1, True, alpha=alpha, gamma=0.9
    )
    assert table[0, 1] == alpha


@verifies
@pytest.mark.parametrize("q_learning_update", implementations(NAME))
@given(case=q_learning_cases())
def test_every_bad_argument_is_named(q_learning_update: Implementation, case: Case) -> None:
    """Any argument of the wrong rank, of the wrong batch length, not finite (reference) or not a
    tensor (torch) is refused with an error that names that argument."""
    assume(np.ndim(case["state"]) == 1)  # a scalar transition has no batch to mismatch
    assert_bad_arguments_are_named(
        NAME,
        q_learning_update,
        case,
        batch=("state", "action", "reward", "next_state", "terminated"),
    )


@verifies
@needs_torch
@pytest.mark.parametrize("dtype", ["float32", "float64"])
@pytest.mark.parametrize("terminated", [False, True])
@given(alpha=unit_interval(), gamma=unit_interval())
def test_torch_accepts_python_scalars_like_the_reference(
    dtype: str, terminated: bool, alpha: float, gamma: float
) -> None:
    """One transition given as plain Python numbers (and as NumPy scalars) updates the table as
    0-d tensors do, and as the reference does on the same numbers: the contract takes scalars."""
    import torch

    from rlverify.torch import q_learning_update

    table = np.array([[0.5, -1.0], [2.0, 0.25], [1.0, 3.0]])
    q_table = torch.tensor(table, dtype=getattr(torch, dtype))
    scalars = (0, 1, 1.5, 2, terminated)
    got = q_learning_update(q_table, *scalars, alpha=alpha, gamma=gamma)
    as_tensors = q_learning_update(
        q_table,
        torch.tensor(0),
        torch.tensor(1),
        torch.tensor(1.5, dtype=q_table.dtype),
        torch.tensor(2),
        torch.tensor(terminated),
        alpha=alpha,
        gamma=gamma,
    )
    torch.testing.assert_close(got, as_tensors, rtol=0, atol=0)
    numpy_scalars = (np.int64(0), np.int32(1), np.float64(1.5), np.int64(2), np.bool_(terminated))
    from_numpy = q_learning_update(q_table, *numpy_scalars, alpha=alpha, gamma=gamma)  # type: ignore[arg-type]
    torch.testing.assert_close(from_numpy, got, rtol=0, atol=0)
    assert got.dtype == q_table.dtype
    expected = reference.q_learning_update(table, *scalars, alpha=alpha, gamma=gamma)
    tolerance = 0 if dtype == "float64" else 1e-5
    np.testing.assert_allclose(got.double().numpy(), expected, rtol=tolerance, atol=tolerance)


@verifies
@needs_torch
@pytest.mark.parametrize(
    ("changes", "error", "pattern"),
    [
        ({"state": 0.5}, ValueError, r"^state must be an integer, got 0\.5$"),
        ({"action": True}, ValueError, r"^action must be an integer, got True$"),
        ({"reward": False}, ValueError, r"^reward must be a real number, got False$"),
        ({"terminated": 1}, ValueError, r"^terminated must be a bool, got 1$"),
        ({"next_state": "2"}, TypeError, r"^next_state must be a torch.Tensor, got str$"),
        ({"next_state": 1.5}, ValueError, r"^next_state must be an integer, got 1\.5$"),
        # NumPy 2 writes np.True_ as "np.True_", NumPy 1 as "True".
        (
            {"next_state": np.True_},
            ValueError,
            r"^next_state must be an integer, got (np\.True_|True)$",
        ),
        ({"state": 3}, IndexError, r"^state holds 3, outside the 3 states of q_table"),
    ],
)
def test_torch_scalars_of_the_wrong_kind_are_named(
    changes: dict[str, object], error: type[Exception], pattern: str
) -> None:
    """A scalar that is not of its argument's kind (an index, a reward, a flag) is refused by name."""
    import torch

    from rlverify.torch import q_learning_update

    arguments: dict[str, object] = {
        "state": 0, "action": 1, "reward": 1.0, "next_state": 2, "terminated": False, **changes
    }  # fmt: skip
    with pytest.raises(error, match=pattern):
        q_learning_update(torch.zeros(3, 2), **arguments, alpha=0.5, gamma=0.9)  # type: ignore[arg-type]


@verifies
@needs_torch
def test_torch_computes_a_float64_table_in_float64() -> None:
    """On a float64 table every number of the update stays float64, a Python reward and γ included:
    one transition gives exactly q + α(r + γ max_a' Q(s', a') − q) in Python floats (which are
    float64), for numbers such as 0.1 and 0.9 that float32 cannot hold."""
    import torch

    from rlverify.torch import q_learning_update

    table = np.array([[1 / 3, -2 / 7], [0.7, 1 / 9], [np.pi, -1 / 11]])
    q, best, alpha, gamma, reward = table[0, 1], table[2].max(), 0.3, 0.9, 0.1
    expected = q + alpha * (reward + gamma * best - q)
    q_table = torch.tensor(table)
    transition = (0, 1, reward, 2, False)
    as_tensors = (torch.tensor(0), torch.tensor(1), torch.tensor(reward, dtype=torch.float64),
                  torch.tensor(2), torch.tensor(False))  # fmt: skip
    for arguments in (transition, as_tensors):
        got = q_learning_update(q_table, *arguments, alpha=alpha, gamma=gamma)
        assert got.dtype == torch.float64
        assert got[0, 1].item() == expected
        assert torch.equal(got[1:], q_table[1:]) and got[0, 0].item() == table[0, 0]


@verifies
@needs_torch
def test_torch_puts_python_scalars_on_the_tables_device_not_the_default_one() -> None:
    """Python numbers for one transition become tensors on ``q_table``'s device, whatever torch's
    default device is (here meta, standing in for ``torch.set_default_device("cuda")``): the update
    of a CPU table is the same inside ``with torch.device("meta")`` as outside it."""
    import torch

    from rlverify.torch import q_learning_update

    q_table = torch.tensor([[0.5, -1.0], [2.0, 0.25], [1.0, 3.0]], dtype=torch.float64)
    for terminated in (False, True):
        transition = (0, 1, 1.5, 2, terminated)
        outside = q_learning_update(q_table, *transition, alpha=0.5, gamma=0.9)
        with torch.device("meta"):
            inside = q_learning_update(q_table, *transition, alpha=0.5, gamma=0.9)
        assert inside.device == q_table.device
        assert torch.equal(inside, outside)


@verifies
@needs_torch
@pytest.mark.parametrize("dtype", ["float16", "float32"])
def test_torch_rounds_rewards_to_the_tables_dtype_first(dtype: str) -> None:
    """The update runs in the table's dtype: a float64 reward on a lower-precision table gives the
    same table, bit for bit, as the reward rounded to the table's dtype beforehand (adding it in
    float64 and rounding once at the end would differ in the last bit, now and then)."""
    import torch

    from rlverify.torch import q_learning_update

    rng = np.random.default_rng(7)
    S, A, N = 4, 3, 64
    low = getattr(torch, dtype)
    q_table = torch.tensor(rng.normal(size=(S, A)), dtype=low)
    state, next_state = (torch.from_numpy(rng.integers(0, S, N)) for _ in range(2))
    action = torch.from_numpy(rng.integers(0, A, N))
    reward = torch.from_numpy(rng.normal(size=N))  # float64
    terminated = torch.from_numpy(rng.random(N) < 0.2)
    transitions = (state, action, reward, next_state, terminated)
    got = q_learning_update(q_table, *transitions, alpha=0.3, gamma=0.9)
    rounded = (state, action, reward.to(low), next_state, terminated)
    expected = q_learning_update(q_table, *rounded, alpha=0.3, gamma=0.9)
    assert got.dtype == low
    assert torch.equal(got, expected)


@verifies
@needs_torch
@pytest.mark.parametrize(
    ("dtype", "on_host"),
    [("float32", True), ("float64", True), ("float16", False), ("bfloat16", False)],
)
def test_torch_cpu_float_tables_take_the_host_loop_and_others_the_tensor_loop(
    dtype: str, on_host: bool
) -> None:
    """A CPU table of float32 or float64 is updated by the NumPy loop (no torch dispatch per scalar,
    as documented); half-precision tables, which NumPy cannot view (bfloat16) or would compute
    differently, by the tensor loop. Both loops give the same numbers, so a spy tells them apart."""
    import torch

    from rlverify.torch import q_learning as module

    calls: list[str] = []
    host, tensors = module._recurrence_on_host, module._recurrence_with_tensors

    def spy(name: str, loop: object) -> object:
        def wrapped(*args: object) -> None:
            calls.append(name)
            loop(*args)  # type: ignore[operator]

        return wrapped

    q_table = torch.tensor([[0.5, -1.0], [2.0, 0.25]], dtype=getattr(torch, dtype))
    with (
        mock.patch.object(module, "_recurrence_on_host", spy("host", host)),
        mock.patch.object(module, "_recurrence_with_tensors", spy("tensors", tensors)),
    ):
        got = module.q_learning_update(q_table, 0, 1, 1.0, 1, False, alpha=0.5, gamma=0.5)
    assert calls == ["host" if on_host else "tensors"]
    assert got[0, 1].item() == -1.0 + 0.5 * (1.0 + 0.5 * 2.0 + 1.0)  # exact in every dtype
