"""ε-greedy judged over repeated calls on the same rows.

Stable-Baselines3's ``predict`` draws one uniform number per call: the whole batch explores, or the
whole batch is greedy. Over calls each row's action still follows the ε-greedy distribution, so the
code is right; within one call on tiled rows it looks wrong (all 2000 copies of a row agree). When
one call's frequencies disagree, the kit calls the implementation 2000 times on the original rows
(the same generator, advancing) and judges the frequencies over calls: one coin per call passes,
a wrong distribution (ε not applied, exploration that excludes the greedy action, another ε) fails
there too and is named.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
from numpy.typing import NDArray
from torch import Tensor

from rlverify.testing import EquationMismatch, check_equation

# Thousands of calls per case, judged over calls (nox -s slow).
pytestmark = pytest.mark.slow

EXAMPLES = 40


def one_coin(q_values: Tensor, *, epsilon: float, rng: torch.Generator | None) -> Tensor:
    """SB3's predict: one uniform for the whole batch."""
    B, A = q_values.shape
    if torch.rand((), generator=rng) < epsilon:
        return torch.randint(A, (B,), generator=rng)
    return q_values.argmax(dim=1)


def one_coin_numpy(
    q_values: NDArray[np.float64], *, epsilon: float, rng: np.random.Generator
) -> NDArray[np.int64]:
    B, A = q_values.shape
    if rng.random() < epsilon:
        return np.asarray(rng.integers(A, size=B), dtype=np.int64)
    return np.asarray(q_values.argmax(axis=1), dtype=np.int64)


def one_coin_half_epsilon(
    q_values: Tensor, *, epsilon: float, rng: torch.Generator | None
) -> Tensor:
    """A wrong ε: explores with probability ε/2."""
    B, A = q_values.shape
    if torch.rand((), generator=rng) < epsilon / 2:
        return torch.randint(A, (B,), generator=rng)
    return q_values.argmax(dim=1)


def one_coin_never_explores(
    q_values: Tensor, *, epsilon: float, rng: torch.Generator | None
) -> Tensor:
    """ε not applied: the coin is drawn and ignored."""
    torch.rand((), generator=rng)
    return q_values.argmax(dim=1)


def one_coin_excludes_greedy(
    q_values: Tensor, *, epsilon: float, rng: torch.Generator | None
) -> Tensor:
    """Explores among the other actions only."""
    B, A = q_values.shape
    greedy = q_values.argmax(dim=1)
    if A > 1 and torch.rand((), generator=rng) < epsilon:
        return (greedy + 1 + torch.randint(A - 1, (B,), generator=rng)) % A
    return greedy


def test_one_coin_per_call_is_not_a_false_alarm() -> None:
    """Over 2000 calls each row explores with probability ε: the ε-greedy distribution."""
    report = check_equation("epsilon_greedy", one_coin, max_examples=EXAMPLES)
    assert report.examples >= EXAMPLES


def test_one_coin_per_call_with_numpy_is_not_a_false_alarm() -> None:
    check_equation("epsilon_greedy", one_coin_numpy, backend="numpy", max_examples=EXAMPLES)


@pytest.mark.parametrize(
    ("implementation", "bug"),
    [
        (one_coin_never_explores, "ignored_epsilon"),
        (one_coin_excludes_greedy, "excludes_greedy_when_exploring"),
        (one_coin_half_epsilon, None),
    ],
)
def test_a_wrong_distribution_over_calls_still_fails(
    implementation: object, bug: str | None
) -> None:
    """Judged over calls, a wrong distribution is still wrong; where a known bug fits, it is named."""
    with pytest.raises(EquationMismatch) as caught:
        check_equation("epsilon_greedy", implementation, max_examples=200)  # type: ignore[arg-type]
    error = caught.value
    assert "over 2000 calls" in error.problem
    if bug is not None:
        assert error.bugs[0] == bug
