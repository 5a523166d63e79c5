"""What SAC's four equations share: the squashed-Gaussian formula their bug hypotheses vary, the
tolerance of a bug whose cancellation the right formula avoids, scales, symbols and texts."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any, Literal

import numpy as np
from hypothesis import strategies as st
from numpy.typing import NDArray

from rlverify.registry.cases import Case, MLPParams, bench_mlp
from rlverify.registry.record import Symbol
from rlverify.registry.strategies import (
    floats,
)
from rlverify.registry.tolerance import DType, Outputs, UlpTolerance

Array = NDArray[np.float64]
LogDet = Literal["exact", "missing", "epsilon", "added", "softplus_threshold"]
"""How a variant writes the tanh correction: exactly, not at all, as log(1 − tanh² u + 1e-6), with
the wrong sign (added to the log-density instead of subtracted), or with a softplus that turns
linear beyond 20 (torch's ``F.softplus``)."""

EPSILON = 1e-6
"""The constant most SAC code adds inside log(1 − tanh² u) to keep it finite."""


@dataclass(frozen=True)
class CancellationTolerance(UlpTolerance):
    """The equation's bound plus ``extra_ulps · eps(dtype)`` times a conditioning, per output
    entry: the tolerance of a bug formula whose cancellation the right formula avoids, so that the
    kit can name it in float32 code."""

    conditioning: Callable[[Case], Outputs]
    extra_ulps: float = 2.0

    def bound(self, case: Case, dtype: DType, expected: Outputs) -> list[Array]:
        eps = float(np.finfo(np.float32 if dtype == "float32" else np.float64).eps)
        base = super().bound(case, dtype, expected)
        extra = self.conditioning(case)
        return [
            b + self.extra_ulps * eps * np.broadcast_to(x, b.shape) for b, x in zip(base, extra)
        ]


def _f64(value: Any) -> Array:
    return np.asarray(value, dtype=np.float64)


def _squash(
    mean: Any,
    log_std: Any,
    noise: Any,
    *,
    log_det: LogDet = "exact",
    log_prob_reduce: Literal["sum", "mean"] = "sum",
    density_at_action: bool = False,
) -> tuple[Array, Array]:
    """The squashed Gaussian's action and log-density, vectorised, with one step of the recipe
    changed (the bug hypotheses' shared formula)."""
    mu, log_sigma, eps = _f64(mean), _f64(log_std), _f64(noise)
    u = mu + np.exp(log_sigma) * eps
    a = np.tanh(u)
    z = (a - mu) / np.exp(log_sigma) if density_at_action else eps
    log_normal = -0.5 * z**2 - 0.5 * np.log(2.0 * np.pi) - log_sigma
    correction = {
        "exact": 2.0 * (np.log(2.0) - u - np.logaddexp(0.0, -2.0 * u)),
        "missing": np.zeros_like(u),
        "epsilon": np.log(1.0 - a**2 + EPSILON),
        "added": -2.0 * (np.log(2.0) - u - np.logaddexp(0.0, -2.0 * u)),
        "softplus_threshold": 2.0
        * (np.log(2.0) - u - np.where(-2.0 * u > 20.0, -2.0 * u, np.logaddexp(0.0, -2.0 * u))),
    }[log_det]
    per_action = log_normal - correction
    log_prob = per_action.mean(axis=1) if log_prob_reduce == "mean" else per_action.sum(axis=1)
    return a, log_prob


def _epsilon_conditioning(mean: Any, log_std: Any, noise: Any) -> Array:
    """Σ_j 1 / (1 − tanh² u_j + 1e-6) per row: log(1 − a² + 1e-6) computes 1 − a² by a
    cancellation, off by an ulp of a² (and by all of 1 − a² where a rounds to ±1), divided by
    what the logarithm sees."""
    a = np.tanh(_f64(mean) + np.exp(_f64(log_std)) * _f64(noise))
    return _f64(np.sum(1.0 / (1.0 - a**2 + EPSILON), axis=1))


def _smallest(q: Array) -> Array:
    return _f64(q.min(axis=0))


def _mean_std_scale(case: Case, states_key: str) -> float:
    """How far the actor's rounding can move u = μ + σε: by the network's amplification of its
    inputs and rounding, once through μ and σ|ε| times through log σ (whose bound's slope is at
    most 3.5 for CleanRL's [−5, 2]), with σ and ε as the case has them."""
    actor: MLPParams = case["actor"]
    assert actor.log_std_bounds is not None
    low, high = actor.log_std_bounds
    _, log_std = actor.numpy_gaussian_actor()(_f64(case[states_key]))
    spread = float(np.max(np.exp(log_std) * np.abs(_f64(case["noise"])), initial=0.0))
    return actor.magnitude() * (1.0 + 0.5 * (high - low) * spread)


def _critic_magnitude(critics: list[MLPParams]) -> float:
    return max(critic.magnitude() for critic in critics)


def _bench_gaussian_actor(rng: np.random.Generator) -> MLPParams:
    """An actor 3 → 32 → 32 → (μ, log σ) for one action dimension."""
    return replace(bench_mlp(rng, [3, 32, 32, 2]), log_std_bounds=(-5.0, 2.0))


def _temperatures() -> st.SearchStrategy[float]:
    """α: 0 (no entropy term), SAC's usual 0.2, 1, or any float32 in [0, 2]."""
    return st.one_of(st.sampled_from([0.0, 0.2, 1.0]), floats(0.0, 2.0))


MEAN = Symbol(r"\mu", "mean", "the Gaussian's mean before the squash, [B, A]")
LOG_STD = Symbol(r"\log\sigma", "log_std", "its log standard deviation, [B, A]")
ACTOR = Symbol(
    r"\pi",
    "actor",
    "the current actor, states [B, F] → (mean [B, A], log_std [B, A])",
)
ALPHA = Symbol(r"\alpha", "alpha", "temperature, ≥ 0")
NOISE_WHY = (
    "The noise comes in as an argument, so every number is a deterministic function of the "
    "inputs; draw it as torch.randn_like(mean)."
)
EPSILON_TITLE = (
    "writes the tanh correction as log(1 − tanh² u + 1e-6), Stable-Baselines3's and CleanRL's "
    "form: finite, but biased where 1 − tanh² u is not large against 1e-6 (|u| beyond about 3); "
    "a deviation to declare, not rlverify's exact form"
)
EPSILON_FIX = (
    "use the exact, stable form 2 * (log(2) - u - softplus(-2 * u)), or declare the epsilon "
    "(torch.distributions' TanhTransform computes the same exact form)"
)
