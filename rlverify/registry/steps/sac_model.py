"""SAC's step, its structure and its numbers: the networks, the optimiser layouts, the wiring and
the reference's prediction of one call (the record, its bugs and its cases are in
:mod:`rlverify.registry.steps.sac`).

This module uses NumPy only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from rlverify import reference
from rlverify.registry.cases import MLPParams
from rlverify.registry.equations.sac.actor_loss import sac_actor_loss_gradient
from rlverify.registry.steps.cases import Arrays, StepCase, actor_updates, with_parameters
from rlverify.registry.steps.ddpg import DDPGWiring
from rlverify.registry.steps.model import (
    EPS32,
    GRADIENT_ULPS,
    Alternative,
    CallPrediction,
    abs_forward,
    add,
    blend,
    blend_bound,
    clip_gradient,
    derivative_scale,
    forward,
    leftover,
    loss_derivative,
    mask_flags,
    network_at,
    tolerance,
    vjp,
    zero_bound,
)
from rlverify.registry.steps.record import StepForm
from rlverify.registry.steps.trajectory import CallRecord

__all__ = [
    "ACTORS",
    "AUTOMATIC",
    "DELAYED",
    "FIXED",
    "FORMS",
    "FRESH_NOISE",
    "NETWORKS",
    "TARGETS",
    "SACWiring",
    "predict_sac_call",
    "sac_target",
    "squashed_log_prob",
    "temperature_of",
]

NETWORKS = (
    "actor",
    "critic_1",
    "critic_2",
    "critic_1_target",
    "critic_2_target",
    "log_alpha",
)
TARGETS = {"critic_1": "critic_1_target", "critic_2": "critic_2_target"}
ACTORS = ("actor",)
CRITICS = ("critic_1", "critic_2")

_OPTIMIZERS = {
    "critic_optimizer": ("critic_1", "critic_2"),
    "actor_optimizer": ("actor",),
    "alpha_optimizer": ("log_alpha",),
}
FORMS = (
    # The automatic temperature: log_alpha and its optimiser (Stable-Baselines3's ent_coef="auto",
    # CleanRL's autotune).
    StepForm(
        _OPTIMIZERS,
        stepped="critic_optimizer, actor_optimizer and alpha_optimizer each stepped once per "
        "call, and no other optimiser",
    ),
    # A fixed temperature: the step declares alpha, and takes no log_alpha, alpha_optimizer or
    # target_entropy.
    StepForm(
        {k: v for k, v in _OPTIMIZERS.items() if k != "alpha_optimizer"},
        declared_by=frozenset({"alpha"}),
        stepped="critic_optimizer and actor_optimizer each stepped once per call, and no other "
        "optimiser (a fixed temperature)",
        without=frozenset({"log_alpha", "target_entropy"}),
        adds=("alpha",),
    ),
    # CleanRL's delay: the actor and the temperature step on the calls whose n_updates is a
    # multiple of policy_frequency, the critics and their targets on every call (before the
    # fresh-noise form: a delayed step takes temperature_noise too).
    StepForm(
        _OPTIMIZERS,
        declared_by=frozenset({"policy_frequency"}),
        stepped="critic_optimizer stepped once per call, actor_optimizer and alpha_optimizer "
        "once on each delayed call and never in between, and no other optimiser",
        adds=("temperature_noise", "policy_frequency", "n_updates"),
    ),
    # The automatic temperature, with fresh noise for a temperature loss taken after the actor's
    # step (CleanRL draws a new sample there).
    StepForm(
        _OPTIMIZERS,
        declared_by=frozenset({"temperature_noise"}),
        stepped="critic_optimizer, actor_optimizer and alpha_optimizer each stepped once per "
        "call, and no other optimiser",
        adds=("temperature_noise",),
    ),
)
AUTOMATIC, FIXED, DELAYED, FRESH_NOISE = 0, 1, 2, 3


@dataclass(frozen=True)
class SACWiring(DDPGWiring):
    """DDPG's wiring (its target actor unused: SAC has none), with SAC's twin critics, entropy
    terms and temperature."""

    twin: Literal["min", "first", "max"] = "min"
    """How the target critics' values combine: their minimum, the first alone, their maximum."""
    entropy_in_target: Literal["minus", "none", "plus"] = "minus"
    """The entropy term of the target: ``− α log π(a'|s')``, left out, or added."""
    next_noise: Literal["next_noise", "noise"] = "next_noise"
    """The noise of the next action: ``next_noise``, or the current states' ``noise``."""
    actor_critics: Literal["min", "first", "target"] = "min"
    """The critics of the actor loss: the online pair's minimum, the first alone, or the target
    pair's minimum."""
    actor_entropy: bool = True
    """The actor loss has its ``α log π`` term."""
    temperature_into_actor: bool = False
    """The temperature loss's log π is not detached and its gradient reaches the actor's step."""
    temperature_sign: float = 1.0
    """``-1``: the temperature loss's sign is flipped."""
    temperature_loss: Literal["log_alpha", "alpha"] = "log_alpha"
    """``−log α·(log π + H̄)`` (Stable-Baselines3's, softlearning's) or ``−α·(log π + H̄)``
    (CleanRL's), a declared convention."""
    target_entropy: float | Literal["-A"] | None = None
    """The target entropy used: ``None`` is the argument, ``"-A"`` minus the action dimension
    (Stable-Baselines3's ``"auto"``)."""
    log_det_epsilon: float | None = None
    """The tanh correction of every log π: the exact ``log(1 − tanh² u)`` (``None``), or
    ``log(1 − tanh² u + ε)`` with this ε (Stable-Baselines3's and CleanRL's ``1e-6``), a declared
    convention."""


def temperature_of(case: StepCase, call: CallRecord) -> float:
    """α at the start of the call: the declared one, or ``exp(log_alpha)``."""
    if case.form == FIXED:
        assert case.alpha is not None
        return float(case.alpha)
    return math.exp(float(np.asarray(call.start["log_alpha"][0])))


def _epsilon_shift(u: NDArray[np.float64], epsilon: float | None) -> NDArray[np.float64]:
    """Each row's ``Σ_j [log(1 − tanh² u_j) − log(1 − tanh² u_j + ε)]``: what log π gains when
    its tanh correction carries ε (zeros for the exact form), from the exact ``log(1 − tanh² u)
    = 2(log 2 − u − softplus(−2u))`` so that it is finite for any ``u``."""
    if epsilon is None:
        return np.zeros(u.shape[0])
    exact = 2.0 * (np.log(2.0) - u - np.logaddexp(0.0, -2.0 * u))
    return np.asarray(np.sum(exact - np.logaddexp(exact, np.log(epsilon)), axis=1))


def squashed_log_prob(
    actor: MLPParams,
    states: NDArray[np.float64],
    noise: NDArray[np.float64],
    epsilon: float | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The squashed Gaussian's action and log π of ``actor`` at ``states`` with ``noise``: the
    reference's, with the tanh correction ``log(1 − tanh² u + ε)`` where ``epsilon`` is given."""
    mean, log_std = actor.numpy_gaussian_actor()(states)
    actions, log_prob = reference.squashed_gaussian(mean, log_std, noise)
    return actions, log_prob + _epsilon_shift(mean + np.exp(log_std) * noise, epsilon)


def _log_prob_size(
    actor: MLPParams,
    states: NDArray[np.float64],
    noise: NDArray[np.float64],
    epsilon: float | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Each row's log π and a bound on what a float32 computation of it rounds: the terms of the
    log-density, and the slopes of log π in μ and log σ times the size of the actor's output;
    with ``epsilon``, also the cancellation in ``1 − tanh² u + ε`` (an ulp of ``tanh² u``, and
    all of ``1 − tanh² u`` where tanh rounds to ±1), relative to what the logarithm sees."""
    gaussian = actor.numpy_gaussian_actor()
    mean, log_std = gaussian(states)
    _, log_prob = squashed_log_prob(actor, states, noise, epsilon)
    sigma = np.exp(log_std)
    u = mean + sigma * noise
    out = abs_forward(actor, states)
    A = mean.shape[1]
    spread = 1.0 + 0.5 * (gaussian.log_std_max - gaussian.log_std_min)
    terms = 0.5 * noise**2 + np.abs(log_std) + 2.0 * np.abs(u) + 2.0
    slopes = (2.0 + (1.0 + 2.0 * sigma * np.abs(noise)) * spread) * (out[:, :A] + out[:, A:] + 1)
    if epsilon is not None:
        a = np.tanh(u)
        terms = terms + 4.0 / (1.0 - a**2 + epsilon)
    return log_prob, np.sum(terms + slopes, axis=1)


def sac_target(
    case: StepCase, index: int, call: CallRecord, wiring: SACWiring
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The SAC target a step wired so computes on call ``index`` (from the actor and critics the
    call started with), and each row's bound on its size (for the rounding tolerance)."""
    batch = case.batches[index]
    assert case.noises is not None
    assert case.next_noises is not None
    actor = network_at(case, call, "actor")
    critics = [
        network_at(case, call, name if wiring.target_critic == "online" else TARGETS[name])
        for name in CRITICS
    ]
    if wiring.twin == "first":
        critics = critics[:1]
    s_next = batch.next_observations if wiring.next_states == "next" else batch.observations
    reward = batch.rewards if wiring.reward == "reward" else np.zeros_like(batch.rewards)
    gamma = case.gamma if wiring.gamma is None else wiring.gamma
    flags = mask_flags(batch, wiring.mask)
    noise = (case.next_noises if wiring.next_noise == "next_noise" else case.noises)[index]
    alpha = temperature_of(case, call)
    epsilon = wiring.log_det_epsilon
    actions, log_prob = squashed_log_prob(actor, s_next, noise, epsilon)
    _, log_prob_size = _log_prob_size(actor, s_next, noise, epsilon)
    if wiring.twin == "min" and wiring.entropy_in_target == "minus" and epsilon is None:
        # The handout's SAC target, from the reference.
        y = reference.sac_critic_target(
            reward,
            s_next,
            flags,
            noise,
            actor=actor.numpy_gaussian_actor(),
            target_critics=[c.numpy_critic() for c in critics],
            gamma=gamma,
            alpha=alpha,
        )
    else:
        # The same steps with the maximum, another entropy term or the ε in the log-density (no
        # reference for those).
        inputs = np.concatenate([s_next, actions], axis=1)
        values = np.stack([forward(c, inputs)[:, 0] for c in critics])
        bootstrap = np.max(values, axis=0) if wiring.twin == "max" else np.min(values, axis=0)
        entropy = {"minus": -alpha, "none": 0.0, "plus": alpha}[wiring.entropy_in_target]
        y = reward + gamma * (1.0 - flags.astype(np.float64)) * (bootstrap + entropy * log_prob)
    inputs = np.concatenate([s_next, actions], axis=1)
    size = np.max(np.stack([abs_forward(c, inputs)[:, 0] for c in critics]), axis=0)
    mask = 1.0 - flags.astype(np.float64)
    return y, np.abs(reward) + gamma * mask * (size + alpha * log_prob_size)


def _critic_magnitude(critics: list[MLPParams]) -> float:
    return max(c.magnitude() for c in critics)


def _epsilon_gradient(
    actor: MLPParams,
    states: NDArray[np.float64],
    noise: NDArray[np.float64],
    alpha: float,
    epsilon: float,
) -> Arrays:
    """∇_θ of ``α/N Σ_i`` :func:`_epsilon_shift`: with ``c = ∂/∂u [log(1 − a²) − log(1 − a² + ε)]
    = −2a·ε/(1 − a² + ε)``, ``α/N Σ_ij c_ij (∇_θ μ_j + σ_j ε_j ∇_θ log σ_j)``."""
    gaussian = actor.numpy_gaussian_actor()
    mean, log_std = gaussian(states)
    sigma = np.exp(log_std)
    a = np.tanh(mean + sigma * noise)
    slope = alpha * (-2.0 * a * epsilon / (1.0 - a**2 + epsilon)) / states.shape[0]
    gradient = [np.zeros_like(theta) for theta in actor.parameters()]
    for i in range(states.shape[0]):
        jac_mean, jac_log_std = gaussian.parameter_jacobian(states[i])
        for j in range(len(gradient)):
            gradient[j] += np.tensordot(slope[i], jac_mean[j], axes=(0, 0))
            gradient[j] += np.tensordot(slope[i] * sigma[i] * noise[i], jac_log_std[j], axes=(0, 0))
    return gradient


def _actor_gradient(
    actor: MLPParams,
    critics: list[MLPParams],
    states: NDArray[np.float64],
    noise: NDArray[np.float64],
    alpha: float,
    epsilon: float | None = None,
) -> tuple[Arrays, Arrays]:
    """The reference's gradient of ``mean(α log π(ã|s) − min_k Q_k(s, ã))`` in the actor's
    parameters (log π with ε in its tanh correction where given), and its rounding tolerance."""
    gradient = sac_actor_loss_gradient(
        {"actor": actor, "critics": critics, "states": states, "noise": noise, "alpha": alpha}
    )
    if epsilon is not None and alpha != 0.0:
        shift = _epsilon_gradient(actor, states, noise, alpha, epsilon)
        gradient = [g + x for g, x in zip(gradient, shift, strict=True)]
    B, A = noise.shape
    log_std = actor.numpy_gaussian_actor()(states)[1]
    reach = 1.0 + np.exp(log_std) * np.abs(noise)
    _, log_prob_size = _log_prob_size(actor, states, noise, epsilon)
    per_row = (_critic_magnitude(critics) + alpha * 4.0) * reach
    weights = np.concatenate([per_row, per_row], axis=1) / B
    weights += (alpha * log_prob_size / B)[:, None]
    _, scale = vjp(actor, states, np.zeros((B, 2 * A)), weights)
    return gradient, tolerance(scale)


def _critic_leak(
    actor: MLPParams,
    critics: list[MLPParams],
    states: NDArray[np.float64],
    noise: NDArray[np.float64],
) -> list[tuple[Arrays, Arrays]]:
    """The actor loss's gradient in each critic's parameters (each row to its smaller critic)."""
    gaussian = actor.numpy_gaussian_actor()
    actions, _ = reference.squashed_gaussian(*gaussian(states), noise)
    inputs = np.concatenate([states, actions], axis=1)
    values = np.stack([forward(c, inputs)[:, 0] for c in critics])
    smallest = np.argmin(values, axis=0)
    B = states.shape[0]
    leaks = []
    for k, critic in enumerate(critics):
        rows = (smallest == k).astype(np.float64)[:, None]
        leaks.append(vjp(critic, inputs, -rows / B, rows / B))
    return leaks


def _temperature_gradient(
    case: StepCase,
    wiring: SACWiring,
    actor: MLPParams,
    states: NDArray[np.float64],
    noise: NDArray[np.float64],
    alpha: float,
    label: str,
) -> Alternative:
    """The gradient in ``log_alpha`` of the temperature loss at log π of ``actor`` with
    ``noise``."""
    log_prob, size = _log_prob_size(actor, states, noise, wiring.log_det_epsilon)
    entropy = wiring.target_entropy
    if entropy is None:
        entropy = case.target_entropy
    elif entropy == "-A":
        entropy = -float(noise.shape[1])
    assert isinstance(entropy, float)
    factor = -wiring.temperature_sign * (alpha if wiring.temperature_loss == "alpha" else 1.0)
    gradient = factor * float(np.mean(log_prob + entropy))
    bound = (
        4.0
        * GRADIENT_ULPS
        * EPS32
        * (1.0 + alpha)
        * float(np.mean(np.abs(log_prob) + size + abs(entropy)))
    )
    return Alternative(label, [np.asarray(gradient)], [np.asarray(bound)])


def predict_sac_call(
    case: StepCase,
    index: int,
    call: CallRecord,
    previous: CallRecord | None,
    wiring: SACWiring,
) -> CallPrediction:
    """One call of a SAC step: the critic step on the sum of both critics' squared errors to the
    SAC target; the actor step on ``mean(α log π(ã|s) − min_k Q_k(s, ã))`` (at the updated or the
    old critics); the temperature step on its loss at log π of the actor before its step
    (Stable-Baselines3) or after it (CleanRL), with ``noise`` or ``temperature_noise``; the soft
    update of both critic targets. α is the one the call started with wherever it is used."""
    batch = case.batches[index]
    assert case.noises is not None
    actor = network_at(case, call, "actor")
    critics = [network_at(case, call, name) for name in CRITICS]
    alpha = temperature_of(case, call)
    s, a = batch.observations, np.asarray(batch.actions, dtype=np.float64)
    B = batch.size
    noise = case.noises[index]
    y, target_size = sac_target(case, index, call, wiring)
    critic_inputs = np.concatenate([s, a], axis=1)
    gradient: Arrays = []
    scale: Arrays = []
    leaks = _critic_leak(actor, critics, s, noise) if wiring.actor_into_critic else None
    for k, critic in enumerate(critics):
        q = forward(critic, critic_inputs)[:, 0]
        du = loss_derivative(q, y, wiring.loss)
        sizes = (
            np.abs(q - y) + abs_forward(critic, critic_inputs)[:, 0] + target_size
        ) * derivative_scale(wiring.loss, B)
        g, sc = vjp(critic, critic_inputs, du[:, None], sizes[:, None])
        if leaks is not None:
            g, sc = add(g, leaks[k][0]), add(sc, leaks[k][1])
        gradient += g
        scale += sc
    if "critic_optimizer" in wiring.accumulate:
        left = [x for name in CRITICS for x in leftover(previous, name, call.start[name])]
        gradient, scale = add(gradient, left), add(scale, [np.abs(x) for x in left])
    gradient, bound = clip_gradient(gradient, tolerance(scale), wiring.clip)
    gradients = {"critic_optimizer": [Alternative("", gradient, bound)]}

    delayed = actor_updates(case, index)
    actor_alpha = alpha if wiring.actor_entropy else 0.0
    alternatives = []
    for label in ("updated", "old") if delayed else ():
        if wiring.actor_critics == "target":
            at = [network_at(case, call, TARGETS[name]) for name in CRITICS]
        else:
            at = [
                with_parameters(
                    case.networks[name],
                    call.after("critic_optimizer", name)
                    if label == "updated"
                    else call.start[name],
                )
                for name in CRITICS
            ]
        if wiring.actor_critics == "first":
            at = at[:1]
        epsilon = wiring.log_det_epsilon
        g, bound = _actor_gradient(actor, at, s, noise, actor_alpha, epsilon)
        if wiring.temperature_into_actor and case.form != FIXED:
            # −c·∇θ mean log π, with c = log α (or α): the temperature loss's backward through
            # a log π that was not detached.
            with_entropy, _ = _actor_gradient(actor, at, s, noise, 1.0, epsilon)
            without, _ = _actor_gradient(actor, at, s, noise, 0.0, epsilon)
            c = wiring.temperature_sign * (
                alpha if wiring.temperature_loss == "alpha" else math.log(alpha)
            )
            g = [x - c * (w - o) for x, w, o in zip(g, with_entropy, without, strict=True)]
        if "actor_optimizer" in wiring.accumulate:
            left = leftover(previous, "actor", g)
            g, bound = add(g, left), add(bound, [GRADIENT_ULPS * EPS32 * np.abs(x) for x in left])
        alternatives.append(Alternative(label, g, bound))
    if delayed:
        gradients["actor_optimizer"] = alternatives

    online: dict[str, Alternative] = {}
    if case.form != FIXED and delayed:
        stepped = with_parameters(case.networks["actor"], call.after("actor_optimizer", "actor"))
        temperature = [
            _temperature_gradient(case, wiring, actor, s, noise, alpha, "before"),
            _temperature_gradient(case, wiring, stepped, s, noise, alpha, "after"),
        ]
        if case.form in (FRESH_NOISE, DELAYED):
            assert case.temperature_noises is not None
            fresh = case.temperature_noises[index]
            temperature.append(
                _temperature_gradient(case, wiring, stepped, s, fresh, alpha, "after, fresh")
            )
        if "alpha_optimizer" in wiring.accumulate:
            left = leftover(previous, "log_alpha", call.start["log_alpha"])
            temperature = [
                Alternative(
                    t.label,
                    add(t.expected, left),
                    add(t.bound, [GRADIENT_ULPS * EPS32 * np.abs(x) for x in left]),
                )
                for t in temperature
            ]
        gradients["alpha_optimizer"] = temperature
    if case.form != FIXED:
        after = call.after("alpha_optimizer", "log_alpha")
        online["log_alpha"] = Alternative("", after, zero_bound(after))

    tau = case.tau if wiring.tau is None else wiring.tau
    assert tau is not None
    targets: dict[str, Alternative] = {}
    for name in CRITICS:
        new, old = call.after("critic_optimizer", name), call.start[TARGETS[name]]
        if wiring.soft == "none":
            end = old
        elif wiring.soft == "before":
            end = blend(call.start[name], old, tau)
        elif wiring.soft == "hard":
            end = [x.copy() for x in new]
        elif wiring.soft == "swapped":
            end = blend(new, old, 1.0 - tau)
        else:
            end = blend(new, old, tau)
        targets[TARGETS[name]] = Alternative(
            "", end, zero_bound(old) if end is old else blend_bound(new, old)
        )
        online[name] = Alternative("", new, zero_bound(new))
    after_actor = call.after("actor_optimizer", "actor")
    online["actor"] = Alternative("", after_actor, zero_bound(after_actor))
    return CallPrediction(gradients=gradients, targets=targets, online=online)
