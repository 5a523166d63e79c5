"""What the reference says a step should have done, and how closely it did it.

A wiring (:mod:`rlverify.registry.steps.wiring`) and the recorded run
(:mod:`rlverify.registry.steps.trajectory`) make, call by call, a :class:`CallPrediction`: the
gradient each optimiser should have applied, and each network's parameters after the call. Each
algorithm's record (``rlverify.registry.steps.<algorithm>``) computes it with the helpers here,
from the reference (:mod:`rlverify.reference`: the targets, the deterministic policy gradient, the
soft update, and the networks' Jacobians) in float64, at the parameters the step actually started
from; where a prediction depends on what an optimiser did (the targets follow the *updated* online
network, the actor may be differentiated at the updated critic), it reads the recorded parameters
after that optimiser's step, so that any optimiser, SGD or Adam or another, can be used inside the
step.

This module uses NumPy only.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from rlverify import reference
from rlverify.reference.networks import MLP
from rlverify.registry.cases import MLPParams
from rlverify.registry.steps.cases import Arrays, BatchArrays, StepCase, with_parameters
from rlverify.registry.steps.trajectory import CallRecord, Trajectory
from rlverify.registry.steps.wiring import Loss, Mask

__all__ = [
    "GRADIENT_ULPS",
    "UPDATE_ULPS",
    "Alternative",
    "CallPrediction",
    "abs_forward",
    "add",
    "blend",
    "blend_bound",
    "clip_gradient",
    "derivative_scale",
    "forward",
    "leftover",
    "loss_derivative",
    "mask_flags",
    "max_excess",
    "network_at",
    "observed_predictions",
    "tolerance",
    "vjp",
    "within",
    "zero_bound",
]

EPS32 = float(np.finfo(np.float32).eps)

GRADIENT_ULPS = 8.0
"""The gradient tolerance, in float32 epsilons times the gradient's *term scale*: the sum over the
batch of each row's loss-derivative size (``|δ|`` plus the absolute forward passes that make the
prediction and the target) times the Jacobian of the absolute network (``|W|``, ``|b|``, no
activation, at ``|x|``). That scale bounds every product and sum the float32 forward and backward
passes round, so the error is a few epsilons of it; over 4,000 calls of correct steps (CleanRL- and
hand-written losses, seeds not chosen) the largest error was 0.9 of one epsilon of it (DQN) and 0.6
(DDPG's critic), so 8 leaves a margin of nine, while every wiring bug changes whole terms."""

UPDATE_ULPS = 8.0
"""The target-update tolerance, in float32 epsilons times ``|θ| + |θ'|``: a blend
``τθ + (1−τ)θ'`` rounds two products and a sum (three epsilons at most), whichever way it is
written (``lerp_``, ``mul_`` then ``add_``, a fresh tensor copied in); ``lerp_`` stayed below 0.06
of one epsilon over 4,000 updates."""


# --- the reference's numbers --------------------------------------------------------------------


def forward(params: MLPParams, inputs: NDArray[np.float64]) -> NDArray[np.float64]:
    return params.numpy_network().forward(inputs)


def vjp(
    params: MLPParams,
    inputs: NDArray[np.float64],
    upstream: NDArray[np.float64],
    size: NDArray[np.float64] | None = None,
) -> tuple[Arrays, Arrays]:
    """``Σ_i upstream_i · ∂net(inputs_i)/∂θ``, one array per parameter, by the reference's
    Jacobians; and, for its rounding tolerance, ``Σ_i size_i · J⁺_i`` (zeros without ``size``),
    where ``J⁺`` is the Jacobian of the *absolute network* (``|W|``, ``|b|``, no activation) at
    ``|x|``: a bound on every term the float32 backward pass multiplies and adds, including the
    pre-activations whose cancellation a plain ``|J|`` would hide."""
    network = params.numpy_network()
    absolute = MLP(
        [np.abs(w) for w in params.weights],
        [np.abs(b) for b in params.biases],
        hidden_activation="identity",
        output_activation="identity",
    )
    total = [np.zeros_like(p) for p in params.parameters()]
    scale = [np.zeros_like(p) for p in params.parameters()]
    for index, (x, u) in enumerate(zip(inputs, upstream, strict=True)):
        if np.any(u):
            jacobians, _ = network.jacobian(x)
            for j, jacobian in enumerate(jacobians):
                total[j] += np.tensordot(u, jacobian, axes=(0, 0))
        if size is not None and np.any(size[index]):
            bounds, _ = absolute.jacobian(np.abs(x))
            for j, jacobian in enumerate(bounds):
                scale[j] += np.tensordot(size[index], jacobian, axes=(0, 0))
    return total, scale


def abs_forward(params: MLPParams, inputs: NDArray[np.float64]) -> NDArray[np.float64]:
    """The network evaluated with ``|W|``, ``|b|``, ``|x|`` and no activation: a bound on the size of
    every sum a float32 forward pass adds up (``|tanh z| ≤ |z|``), hence on its rounding."""
    a = np.abs(inputs)
    for w, b in zip(params.weights, params.biases, strict=True):
        a = a @ np.abs(w).T + np.abs(b)
    return a


def mask_flags(batch: BatchArrays, mask: Mask) -> NDArray[np.bool_]:
    """The ``terminated`` array whose ``1 − d`` is the wiring's mask, for the reference's targets."""
    term, trunc = batch.terminated, batch.truncated
    flags = {
        "terminated": term,
        "done": term | trunc,
        "none": np.zeros_like(term),
        "inverted": ~term,
        "terminal_before_limit": term & ~trunc,
        "truncated": trunc,
    }
    return np.asarray(flags[mask], dtype=np.bool_)


def loss_derivative(
    q: NDArray[np.float64], y: NDArray[np.float64], loss: Loss
) -> NDArray[np.float64]:
    """``∂L/∂q_i`` of each prediction."""
    B = q.shape[0]
    if loss == "broadcast":  # mean over all pairs (i, j) of (q_i − y_j)²
        return np.asarray(2.0 * (q - np.mean(y)) / B, dtype=np.float64)
    delta = q - y
    if loss == "huber":
        return np.asarray(np.clip(delta, -1.0, 1.0) / B, dtype=np.float64)
    if loss == "sum":
        return np.asarray(2.0 * delta, dtype=np.float64)
    return np.asarray(2.0 * delta / B, dtype=np.float64)


def derivative_scale(loss: Loss, B: int) -> float:
    """How a loss derivative scales the size of its TD error: ``2/B`` for the mean squared error."""
    return {"mse": 2.0 / B, "huber": 1.0 / B, "sum": 2.0, "broadcast": 2.0 / B}[loss]


def tolerance(scale: Arrays) -> Arrays:
    """:data:`GRADIENT_ULPS` · eps(float32) · the largest term scale in each parameter tensor."""
    return [
        np.full(t.shape, GRADIENT_ULPS * EPS32 * (float(np.max(t)) if t.size else 0.0))
        for t in scale
    ]


def clip_gradient(gradient: Arrays, bound: Arrays, max_norm: float | None) -> tuple[Arrays, Arrays]:
    if max_norm is None:
        return gradient, bound
    norm = float(np.sqrt(sum(float(np.sum(g * g)) for g in gradient)))
    factor = min(1.0, max_norm / (norm + 1e-6))
    return [g * factor for g in gradient], [b * factor for b in bound]


def add(a: Arrays, b: Arrays) -> Arrays:
    return [x + y for x, y in zip(a, b, strict=True)]


def blend(online: Arrays, target: Arrays, tau: float) -> Arrays:
    return reference.soft_update(target, online, tau=tau)


def blend_bound(online: Arrays, target: Arrays) -> Arrays:
    return [UPDATE_ULPS * EPS32 * (np.abs(o) + np.abs(t)) for o, t in zip(online, target)]


def zero_bound(arrays: Arrays) -> Arrays:
    return [np.zeros_like(a) for a in arrays]


def network_at(case: StepCase, call: CallRecord, name: str) -> MLPParams:
    return with_parameters(case.networks[name], call.start[name])


def leftover(previous: CallRecord | None, network: str, like: Arrays) -> Arrays:
    if previous is None or network not in previous.leftover:
        return [np.zeros_like(p) for p in like]
    return previous.leftover[network]


# --- predictions --------------------------------------------------------------------------------


@dataclass(frozen=True)
class Alternative:
    """One acceptable value of an observed quantity, with its tolerance."""

    label: str
    expected: Arrays
    bound: Arrays


@dataclass
class CallPrediction:
    """What one call should have done."""

    gradients: dict[str, list[Alternative]]
    """For each optimiser, the gradients it may apply (any one of them is right)."""
    targets: dict[str, Alternative]
    """Each target network's parameters after the call."""
    online: dict[str, Alternative]
    """Each online network's parameters after the call."""


# --- comparing ----------------------------------------------------------------------------------


def within(got: Sequence[NDArray[np.float64]], want: Alternative, slack: float = 1.0) -> bool:
    """Whether ``got`` matches ``want`` within ``slack`` times its tolerance (NaN never does)."""
    if len(got) != len(want.expected):
        return False
    for g, e, b in zip(got, want.expected, want.bound, strict=True):
        if g.shape != e.shape:
            return False
        error = np.abs(g - e)
        if np.any(np.isnan(error)) or np.any(error > slack * b):
            return False
    return True


def max_excess(got: Sequence[NDArray[np.float64]], want: Alternative) -> tuple[int, float, float]:
    """The parameter tensor with the largest error beyond tolerance: its index, that error, and the
    tolerance there."""
    worst = (0, 0.0, 0.0)
    best_excess = -np.inf
    for index, (g, e, b) in enumerate(zip(got, want.expected, want.bound, strict=True)):
        error = np.abs(g - e)
        excess = np.where(np.isnan(error), np.inf, error - b)
        at = int(np.argmax(excess)) if excess.size else 0
        if excess.size and float(excess.flat[at]) > best_excess:
            best_excess = float(excess.flat[at])
            worst = (index, float(error.flat[at]), float(b.flat[at]))
    return worst


def observed_predictions(
    trajectory: Trajectory, predictions: Sequence[CallPrediction], slack: float = 1.0
) -> bool:
    """Whether every observed quantity of ``trajectory`` matches ``predictions``: each optimiser's
    gradient (one of its alternatives), every target and online network after each call."""
    for call, prediction in zip(trajectory.calls, predictions, strict=True):
        for optimizer, alternatives in prediction.gradients.items():
            event = call.event(optimizer)
            if event is None:
                return False
            if not any(within(event.gradient, alt, slack) for alt in alternatives):
                return False
        for name, want in (prediction.targets | prediction.online).items():
            if not within(call.end[name], want, slack):
                return False
    return True
