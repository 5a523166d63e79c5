"""Tests of ε-greedy action selection."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from hypothesis import given

from rlverify.registry import Case
from rlverify.testing.strategies import epsilon_greedy_cases
from tests.helpers import (
    BACKENDS,
    TORCH_DTYPES,
    assert_bad_arguments_are_named,
    assert_cross_check,
    needs_torch,
)

NAME = "epsilon_greedy"
verifies = pytest.mark.verifies(NAME)


def _sample(backend: tuple[str, str], q: np.ndarray, epsilon: float, seed: int) -> np.ndarray:
    """Actions from one backend's epsilon_greedy on ``q``, with a generator seeded by ``seed``."""
    library, dtype = backend
    if library == "numpy":
        from rlverify.reference import epsilon_greedy

        return epsilon_greedy(q, epsilon=epsilon, rng=np.random.default_rng(seed))
    import torch

    from rlverify.torch import epsilon_greedy as torch_epsilon_greedy

    actions = torch_epsilon_greedy(
        torch.tensor(q, dtype=getattr(torch, dtype)),
        epsilon=epsilon,
        rng=torch.Generator().manual_seed(seed),
    )
    assert actions.dtype == torch.int64
    result: np.ndarray = actions.numpy()
    return result


@verifies
@pytest.mark.parametrize("dtype", TORCH_DTYPES)
def test_torch_matches_reference(dtype: str) -> None:
    """Both samplers follow the formula's distribution: each row, sampled 2000 times, picks each
    action within 6 standard errors of its exact probability (ε/A, plus 1 − ε on the greedy one)."""
    assert_cross_check(NAME, dtype)  # type: ignore[arg-type]


@verifies
@pytest.mark.parametrize("backend", BACKENDS)
@given(case=epsilon_greedy_cases())
def test_zero_epsilon_is_greedy(backend: tuple[str, str], case: Case) -> None:
    """With ε = 0 every action is the argmax (the lowest index among ties), whatever the seed."""
    actions = _sample(backend, case["q_values"], 0.0, case["seed"])
    np.testing.assert_array_equal(actions, np.argmax(case["q_values"], axis=1))


@verifies
@pytest.mark.parametrize("backend", BACKENDS)
@given(case=epsilon_greedy_cases())
def test_actions_are_valid_indices_one_per_row(backend: tuple[str, str], case: Case) -> None:
    """The result holds one action per row, each in 0..A−1."""
    q = case["q_values"]
    actions = _sample(backend, q, case["epsilon"], case["seed"])
    assert actions.shape == (q.shape[0],)
    assert np.all((actions >= 0) & (actions < q.shape[1]))


@verifies
@pytest.mark.parametrize("backend", BACKENDS)
@given(case=epsilon_greedy_cases())
def test_same_seed_same_actions(backend: tuple[str, str], case: Case) -> None:
    """The generator is the only source of randomness: the same seed gives the same actions, and
    another seed other ones.

    Checked on 500 copies of the rows with ε = 1/2: with two or more actions, each row disagrees
    between two independent streams with probability at least 1/8, so all 500 agreeing by chance
    has probability below (7/8)⁵⁰⁰ ≈ 10⁻²⁹.
    """
    q = np.repeat(case["q_values"], 500, axis=0)
    first = _sample(backend, q, 0.5, case["seed"])
    second = _sample(backend, q, 0.5, case["seed"])
    np.testing.assert_array_equal(first, second)
    other = _sample(backend, q, 0.5, (case["seed"] + 1) % 2**32)
    assert not np.array_equal(first, other) or q.shape[1] == 1


@verifies
@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize(("epsilon", "A"), [(0.1, 2), (0.3, 4), (1.0, 3), (0.75, 6)])
def test_greedy_frequency_is_one_minus_epsilon_plus_epsilon_over_a(
    backend: tuple[str, str], epsilon: float, A: int
) -> None:
    """The greedy action is chosen with probability 1 − ε + ε/A, every other one with ε/A.

    The greedy action is taken when not exploring (1 − ε) and also when exploring picks it (ε/A).
    Checked on n = 40 000 draws with a fixed seed: each frequency must lie within 5 standard errors
    of its probability, a false alarm rate below 6·10⁻⁷ per frequency had the seed been random.
    """
    n = 40_000
    q = np.tile(np.arange(A, dtype=np.float64)[::-1], (n, 1))  # action 0 is greedy in every row
    actions = _sample(backend, q, epsilon, seed=12345)
    frequency = np.bincount(actions, minlength=A) / n
    p = np.full(A, epsilon / A)
    p[0] += 1.0 - epsilon
    standard_error = np.sqrt(p * (1.0 - p) / n)
    assert np.all(np.abs(frequency - p) <= 5.0 * standard_error + 1e-12), (frequency, p)


@verifies
@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize(
    ("epsilon", "pattern"),
    [
        (-0.1, r"epsilon must be in \[0, 1\], got -0.1"),
        (1.1, r"got 1.1"),
        ("0.1", r"epsilon must be a real"),
    ],
)
def test_rejects_epsilon_outside_unit_interval(
    backend: tuple[str, str], epsilon: Any, pattern: str
) -> None:
    """ε outside [0, 1] is refused, naming ε and its value."""
    with pytest.raises(ValueError, match=pattern):
        _sample(backend, np.zeros((2, 2)), epsilon, 0)


@verifies
def test_reference_rejects_a_generator_of_the_wrong_kind() -> None:
    """The reference needs a numpy Generator (the legacy global state would make runs irreproducible)."""
    from rlverify.reference import epsilon_greedy

    with pytest.raises(
        ValueError, match=r"rng must be a numpy\.random\.Generator, got RandomState"
    ):
        epsilon_greedy(np.zeros((1, 2)), epsilon=0.5, rng=np.random.RandomState(0))  # type: ignore[arg-type]


@verifies
@needs_torch
def test_torch_rejects_a_generator_of_the_wrong_kind() -> None:
    """The torch version needs a torch.Generator (or None for torch's global generator)."""
    import torch

    from rlverify.torch import epsilon_greedy

    with pytest.raises(ValueError, match=r"rng must be a torch\.Generator or None, got Generator"):
        epsilon_greedy(torch.zeros(1, 2), epsilon=0.5, rng=np.random.default_rng(0))  # type: ignore[arg-type]


@verifies
@pytest.mark.parametrize("backend", BACKENDS)
@given(case=epsilon_greedy_cases())
def test_every_bad_argument_is_named(backend: tuple[str, str], case: Case) -> None:
    """Any argument of the wrong rank, of the wrong batch length, not finite (reference) or not a
    tensor (torch) is refused with an error that names that argument."""
    assert_bad_arguments_are_named(NAME, backend, case, batch=())


@verifies
@pytest.mark.parametrize("backend", BACKENDS)
def test_rejects_rows_without_actions(backend: tuple[str, str]) -> None:
    """Q-values with no action column are refused: there is nothing to choose from."""
    with pytest.raises(
        ValueError, match=r"^q_values needs at least one action, got shape \(2, 0\)"
    ):
        _sample(backend, np.zeros((2, 0)), 0.5, 0)


def _first_draw(library: str, seed: int) -> float:
    """The uniform number a generator seeded by ``seed`` draws first (for row 0), as a float."""
    if library == "numpy":
        return float(np.random.default_rng(seed).random())
    import torch

    return float(torch.rand(1, generator=torch.Generator().manual_seed(seed)))


def _first_uniform_action(library: str, seed: int, A: int) -> int:
    """The uniform action that generator draws for row 0 when it explores."""
    if library == "numpy":
        rng = np.random.default_rng(seed)
        rng.random()
        return int(rng.integers(A))
    import torch

    generator = torch.Generator().manual_seed(seed)
    torch.rand(1, generator=generator)
    return int(torch.randint(A, (1,), generator=generator))


@verifies
@pytest.mark.parametrize("backend", BACKENDS)
def test_a_draw_equal_to_epsilon_does_not_explore(backend: tuple[str, str]) -> None:
    """A row explores when its uniform draw u ∈ [0, 1) is below ε: u < ε has probability exactly
    ε, and ε = 0 never explores, while u ≤ ε would explore at ε = 0 whenever u is 0.

    Checked at the boundary: with ε set to the very number the row draws, the row is greedy (the
    seed is one whose uniform action for that row is not the greedy one, so exploring shows)."""
    A, seed = 1000, 5
    q = np.zeros((1, A))
    q[0, A - 1] = 1.0  # the greedy action is the last one
    assert _first_uniform_action(backend[0], seed, A) != A - 1  # exploring would show
    epsilon = _first_draw(backend[0], seed)
    np.testing.assert_array_equal(_sample(backend, q, epsilon, seed), [A - 1])


@verifies
@needs_torch
def test_torch_without_a_generator_draws_from_torch_global_generator() -> None:
    """``rng=None`` takes torch's global generator: after ``torch.manual_seed(s)`` the actions are
    those of a ``torch.Generator`` seeded with ``s`` (the same stream on the CPU)."""
    import torch

    from rlverify.torch import epsilon_greedy

    q = torch.tensor(np.tile(np.arange(4, dtype=np.float64), (200, 1)))
    expected = epsilon_greedy(q, epsilon=0.5, rng=torch.Generator().manual_seed(11))
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(11)
        got = epsilon_greedy(q, epsilon=0.5, rng=None)
    assert torch.equal(got, expected)
    assert not torch.equal(expected, q.argmax(dim=1))  # some rows explored: the stream shows


@verifies
@needs_torch
def test_torch_draws_on_the_device_of_q_values_and_refuses_a_generator_elsewhere() -> None:
    """The random numbers are drawn on the device of ``q_values``, so the actions come back there;
    a generator on another device is refused, naming both devices. (The meta device stands in for
    an accelerator: it holds shapes and devices, no data.)"""
    import torch

    from rlverify.torch import epsilon_greedy

    q = torch.zeros(3, 4, device="meta")
    actions = epsilon_greedy(q, epsilon=0.5, rng=None)
    assert actions.device == q.device
    assert actions.shape == (3,)
    assert actions.dtype == torch.int64
    with pytest.raises(ValueError, match=r"^rng is on cpu but q_values on meta$"):
        epsilon_greedy(q, epsilon=0.5, rng=torch.Generator())


@verifies
@needs_torch
@pytest.mark.parametrize("default_dtype", ["float32", "float64"])
@pytest.mark.parametrize("A", [1, 2, 5])
def test_torch_one_row_on_the_host_acts_as_the_batch_formula(A: int, default_dtype: str) -> None:
    """One row on the CPU (an agent acting on one observation) gives what the batch formula
    ``where(rand < ε, randint, argmax)`` gives from the same generator, and leaves the generator
    in the same state. ε runs over the row's own draw and values a hair
    (1e-12) either side of it, which round to that draw in float32: torch compares the draw with
    ε in float32, so ε a hair above the draw does not explore (a comparison in double would).
    With torch's default dtype set to float64 the draws are float64 and compared in double."""
    import torch

    from rlverify.torch import epsilon_greedy

    before = torch.get_default_dtype()
    torch.set_default_dtype(getattr(torch, default_dtype))
    try:
        for seed in range(40):
            q = torch.tensor([[0.0, 1.0, 1.0, -2.0, 1.0][:A]])
            draw = float(torch.rand(1, generator=torch.Generator().manual_seed(seed)))
            for epsilon in (0.0, 1.0, 0.05, 0.5, draw, draw + 1e-12, draw - 1e-12):
                epsilon = min(max(epsilon, 0.0), 1.0)
                ours = torch.Generator().manual_seed(seed)
                theirs = torch.Generator().manual_seed(seed)
                got = epsilon_greedy(q, epsilon=epsilon, rng=ours)
                explore = torch.rand(1, generator=theirs) < epsilon
                uniform = torch.randint(A, (1,), generator=theirs)
                expected = torch.where(explore, uniform, q.argmax(dim=1))
                assert got.dtype == torch.int64 and got.shape == (1,)
                assert torch.equal(got, expected), (seed, epsilon)
                assert torch.equal(ours.get_state(), theirs.get_state())
    finally:
        torch.set_default_dtype(before)
