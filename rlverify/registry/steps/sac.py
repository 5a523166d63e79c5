"""SAC's update step (Haarnoja et al. 2018): the record the kit checks a SAC step by.

``step(batch, *, actor, critic_1, critic_2, critic_1_target, critic_2_target, log_alpha,
actor_optimizer, alpha_optimizer, critic_optimizer, gamma, tau, target_entropy, noise,
next_noise)``: the critic step on the sum of both critics' squared errors to
``y = r + γ(1 − terminated)(min_k Q'_k(s', a') − α log π(a'|s'))``, ``(a', log π)`` the squashed
Gaussian of the *online* actor at ``s'`` with ``next_noise``; the actor step on
``mean(α log π(ã|s) − min_k Q_k(s, ã))`` with ``noise``; the temperature step on
``−log α·(log π + H̄)`` (log π detached; CleanRL's ``−α·(log π + H̄)`` is declared with
``check_update(..., temperature_loss="alpha")``); the soft update of both critic targets. Every
log π is the exact squashed Gaussian's; the common ``log(1 − tanh² u + ε)`` is declared with
``check_update(..., log_det_epsilon=ε)`` (undeclared: ``epsilon_in_log_det``). α is
``exp(log_alpha)`` as the call found it, wherever it is used. The temperature's log π is the
actor's before its step at ``noise`` (Stable-Baselines3's order: temperature, critics, actor) or
after it (CleanRL's: critics, actor, temperature), at ``noise`` or at ``temperature_noise``, the
fresh draw the kit hands a step that declares it. A step that declares ``alpha`` (a float) has a
fixed temperature and takes no ``log_alpha``, ``alpha_optimizer`` or ``target_entropy``. A step
that declares ``policy_frequency`` (with ``n_updates``, counted from 1, and ``temperature_noise``)
steps the actor and the temperature once on the calls whose ``n_updates`` is a multiple of it,
and the critics and their targets on every call (CleanRL's delay, without its inner loop of
``policy_frequency`` actor steps on those calls: the kit judges one step per optimiser a call). The
networks, optimiser layouts, wiring and prediction are beside it, in
:mod:`rlverify.registry.steps.sac_model`.

This module uses NumPy only.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import replace
from typing import Any

import numpy as np
from hypothesis import strategies as st
from numpy.typing import NDArray

from rlverify.registry.steps.cases import (
    GRID,
    STORED_GAMMA,
    STORED_TAU,
    STORED_WIDTH,
    BatchArrays,
    Shape,
    StepCase,
    batches,
    coefficients,
    distinct_seeds,
    seeded_mlp,
)
from rlverify.registry.steps.common import StepBug
from rlverify.registry.steps.ddpg import (
    ACTOR_LOSS_IN_CRITIC_STEP,
    CRITIC_ZERO_GRAD,
    HARD_COPY_INSTEAD_OF_SOFT,
    SOFT_UPDATE_BEFORE_STEP,
    TAU_IGNORED,
    TAU_SWAPPED,
)
from rlverify.registry.steps.record import StepAlgorithm, with_common
from rlverify.registry.steps.sac_model import (
    ACTORS,
    DELAYED,
    FORMS,
    NETWORKS,
    TARGETS,
    SACWiring,
    predict_sac_call,
)
from rlverify.registry.steps.td3 import MAX_OF_TARGET_CRITICS, SINGLE_TARGET_CRITIC
from rlverify.registry.strategies import float_arrays, floats

__all__ = ["SAC", "SACWiring", "predict_sac_call"]

LOG_STD_BOUNDS = (-2.0, 0.5)
"""The actor's log σ range in a step case: wide enough that σ ε moves u, narrow enough that
tanh u rarely saturates (where every actor gradient vanishes)."""

STORED_LOG_ALPHA = -1.0
STORED_TARGET_ENTROPY = -0.5
"""log α and H̄ of a stored batch's case (H̄ is not SB3's default −A, so that a default shows)."""

TARGET_USES_ONLINE_CRITICS = StepBug(
    "target_uses_online_critics",
    "computes the target from the online critics instead of critic_1_target and critic_2_target",
    "y = r + γ·(1 − terminated)·(min(critic_1_target(s', a'), critic_2_target(s', a')) − "
    "α·log π(a'|s')), under torch.no_grad()",
    {"target_critic": "online"},
)

NO_ENTROPY_IN_TARGET = StepBug(
    "no_entropy_in_target",
    "leaves the entropy term out of the target: y bootstraps from min Q'(s', a') alone",
    "subtract α·log π(a'|s') inside the bootstrap: (min_k Q'_k(s', a') − α·next_log_prob)",
    {"entropy_in_target": "none"},
)

ENTROPY_ADDED_IN_TARGET = StepBug(
    "entropy_added_in_target",
    "adds α·log π(a'|s') in the target where it is subtracted (the soft value is min Q' − α log π)",
    "min_k Q'_k(s', a') − alpha * next_log_prob",
    {"entropy_in_target": "plus"},
)

NEXT_ACTION_WITH_CURRENT_NOISE = StepBug(
    "next_action_with_current_noise",
    "samples the next action a' with the current states' noise instead of next_noise (one "
    "draw reused for both samples)",
    "squashed_gaussian(*actor(next_observations), next_noise)",
    {"next_noise": "noise"},
)

ACTOR_ON_TARGET_CRITICS = StepBug(
    "actor_on_target_critics",
    "evaluates the actor loss on the target critics instead of the online ones",
    "actor_loss = (alpha * log_prob - torch.min(critic_1(s, ã), critic_2(s, ã))).mean()",
    {"actor_critics": "target"},
)

ACTOR_ON_ONE_CRITIC = StepBug(
    "actor_on_one_critic",
    "evaluates the actor loss on critic_1 alone: no minimum over the two critics",
    "actor_loss = (alpha * log_prob - torch.min(critic_1(s, ã), critic_2(s, ã))).mean()",
    {"actor_critics": "first"},
)

ACTOR_WITHOUT_ENTROPY = StepBug(
    "actor_without_entropy",
    "leaves α·log π out of the actor loss: the actor maximises min Q alone (DDPG with noise)",
    "actor_loss = (alpha * log_prob - min_q).mean()",
    {"actor_entropy": False},
)

TEMPERATURE_ON_ACTOR_GRAPH = StepBug(
    "temperature_on_actor_graph",
    "does not detach log π in the temperature loss, and its backward reaches the actor's step "
    "(one backward of the summed losses, or the temperature's before actor_optimizer.step())",
    "alpha_loss = -(log_alpha * (log_prob + target_entropy).detach()).mean()",
    {"temperature_into_actor": True},
)

TEMPERATURE_LOSS_SIGN = StepBug(
    "temperature_loss_sign",
    "flips the sign of the temperature loss: α rises while the policy's entropy is above the "
    "target and falls while it is below",
    "alpha_loss = -(log_alpha * (log_prob + target_entropy).detach()).mean()",
    {"temperature_sign": -1.0},
)

ALPHA_FORM_TEMPERATURE_LOSS = StepBug(
    "alpha_form_temperature_loss",
    "takes the temperature loss as −α·(log π + H̄) (CleanRL's form): a gradient in log α "
    "scaled by α; not a bug if meant",
    "if you mean CleanRL's form, declare it: check_update(..., temperature_loss='alpha'); "
    "otherwise -(log_alpha * (log_prob + target_entropy).detach()).mean()",
    {"temperature_loss": "alpha"},
)

LOG_ALPHA_FORM_TEMPERATURE_LOSS = StepBug(
    "log_alpha_form_temperature_loss",
    "takes the temperature loss as −log α·(log π + H̄) although CleanRL's −α·(log π + H̄) was "
    "declared",
    "-(log_alpha.exp() * (log_prob + target_entropy).detach()).mean(), or drop "
    "temperature_loss='alpha' from the check",
    {"temperature_loss": "log_alpha"},
)

TARGET_ENTROPY_IGNORED: tuple[StepBug, ...] = tuple(
    StepBug(
        "target_entropy_ignored",
        f"aims the temperature at {what} instead of the target_entropy argument",
        "use the target_entropy the step is given, not a default",
        {"target_entropy": entropy},
    )
    for entropy, what in (
        ("-A", "−A, minus the action dimension (Stable-Baselines3's 'auto')"),
        (-1.0, "a fixed entropy −1"),
        (0.0, "a fixed entropy 0"),
    )
)

EPSILON_IN_LOG_DET: tuple[StepBug, ...] = tuple(
    StepBug(
        "epsilon_in_log_det",
        f"writes the tanh correction of log π as log(1 − tanh² u + {epsilon:.3g}) ({whose}): "
        "finite, but biased where 1 − tanh² u is not large against the ε; a deviation to "
        "declare, not the exact form",
        "use the exact, stable 2 * (log(2) - u - softplus(-2 * u)) "
        "(rlverify.torch.squashed_gaussian), or, if the ε is meant, declare it: "
        f"check_update(..., log_det_epsilon={epsilon!r})",
        {"log_det_epsilon": epsilon},
    )
    for epsilon, whose in (
        (1e-6, "Stable-Baselines3's and CleanRL's ε"),
        (float(np.finfo(np.float32).eps), "Tianshou's ε, float32's machine epsilon"),
    )
)
"""The common ``+ 1e-6`` (or float32 eps) inside the log-determinant, named as the equation
check names it (``check_equation("squashed_gaussian", ...)``); declared with
``check_update(..., log_det_epsilon=ε)``."""

CRITIC_TARGETS_NOT_UPDATED = StepBug(
    "targets_not_updated",
    "updates neither critic target",
    "end the step with a soft update of critic_1_target and critic_2_target",
    {"soft": "none"},
)

ALPHA_ZERO_GRAD = StepBug(
    "missing_zero_grad",
    "never clears log_alpha's gradient: each temperature step applies this batch's gradient "
    "plus the previous call's",
    "call alpha_optimizer.zero_grad() right before alpha_loss.backward()",
    {"accumulate": {"alpha_optimizer"}},
)

SAC_ACTOR_ZERO_GRAD = StepBug(
    "missing_zero_grad",
    "never clears the actor's gradients: each actor step applies this batch's gradient plus "
    "the previous call's",
    "call actor_optimizer.zero_grad() right before actor_loss.backward()",
    {"accumulate": {"actor_optimizer"}},
)


def _gaussian_actor(seed: int, sizes: list[int]) -> Any:
    return replace(seeded_mlp(seed, sizes), log_std_bounds=LOG_STD_BOUNDS)


def draw_sac_case(draw: st.DrawFn, shape: Shape) -> StepCase:
    """A SAC case: a Gaussian actor and four critics of independent weights, standard-normal-like
    noise in [-2, 2] for each call's ``noise``, ``next_noise`` and ``temperature_noise``, log α in
    [-2, 0.5], a fixed α in (0, 1] for the fixed form and a target entropy in [-3, 1]; for the
    delayed form a policy frequency of 2 (CleanRL's default), 1 or 3 and twice that many
    calls."""
    B, F, hidden = shape.batch, shape.features, shape.hidden
    A = draw(st.integers(1, 2))
    seeds = draw(distinct_seeds(5))
    critics = [seeded_mlp(s, [F + A, *hidden, 1], state_features=F) for s in seeds[1:]]
    networks = {
        "actor": _gaussian_actor(seeds[0], [F, *hidden, 2 * A]),
        "critic_1": critics[0],
        "critic_2": critics[1],
        "critic_1_target": critics[2],
        "critic_2_target": critics[3],
    }
    delay = draw(st.sampled_from([2, 1, 3])) if shape.form == DELAYED else None
    calls = shape.calls if delay is None else 2 * delay
    drawn = tuple(draw(batches(B, F, actions=None, action_dim=A)) for _ in range(calls))

    def noises() -> tuple[NDArray[np.float64], ...]:
        return tuple(draw(float_arrays((B, A), -2.0, 2.0)) for _ in range(calls))

    noise, next_noise, temperature_noise = noises(), noises(), noises()
    return StepCase(
        "sac",
        drawn,
        networks,
        draw(coefficients()),
        draw(coefficients()),
        noises=noise,
        next_noises=next_noise,
        temperature_noises=temperature_noise,
        scalars={"log_alpha": draw(floats(-2.0, 0.5))},
        alpha=draw(floats(0.05, 1.0)),
        target_entropy=draw(floats(-3.0, 1.0)),
        policy_delay=delay,
    )


def stored_sac_case(arrays: BatchArrays) -> StepCase:
    """The case a stored batch of continuous transitions is judged on, called twice."""
    F, A = arrays.observations.shape[1], arrays.actions.shape[1]
    critic = [F + A, STORED_WIDTH, 1]
    networks = {
        "actor": _gaussian_actor(1, [F, STORED_WIDTH, 2 * A]),
        **{
            name: seeded_mlp(seed, critic, state_features=F)
            for seed, name in enumerate(
                ("critic_1", "critic_2", "critic_1_target", "critic_2_target"), start=2
            )
        },
    }
    rng = np.random.default_rng(7)

    def noise() -> NDArray[np.float64]:
        return np.round(rng.uniform(-1.0, 1.0, (arrays.size, A)) * GRID) / GRID

    return StepCase(
        "sac",
        (arrays, arrays),
        networks,
        STORED_GAMMA,
        STORED_TAU,
        noises=(noise(), noise()),
        next_noises=(noise(), noise()),
        temperature_noises=(noise(), noise()),
        scalars={"log_alpha": STORED_LOG_ALPHA},
        alpha=0.25,
        target_entropy=STORED_TARGET_ENTROPY,
    )


def keywords(case: StepCase, index: int) -> Mapping[str, Any]:
    """γ, τ, the target entropy or the fixed α, and the call's noises (the kit passes a step only
    those its form takes)."""
    assert case.noises is not None
    assert case.next_noises is not None
    assert case.temperature_noises is not None
    return {
        "gamma": case.gamma,
        "tau": case.tau,
        "target_entropy": case.target_entropy,
        "alpha": case.alpha,
        "noise": case.noises[index],
        "next_noise": case.next_noises[index],
        "temperature_noise": case.temperature_noises[index],
        "policy_frequency": case.policy_delay or 1,
        "n_updates": index + 1,
    }


SAC = StepAlgorithm(
    name="sac",
    networks=NETWORKS,
    targets=TARGETS,
    forms=FORMS,
    hyperparameters=("gamma", "tau", "target_entropy", "noise", "next_noise"),
    keywords=keywords,
    wiring=SACWiring,
    predict_call=predict_sac_call,
    bugs=with_common(
        CRITIC_ZERO_GRAD,
        SAC_ACTOR_ZERO_GRAD,
        ALPHA_ZERO_GRAD,
        TARGET_USES_ONLINE_CRITICS,
        NO_ENTROPY_IN_TARGET,
        ENTROPY_ADDED_IN_TARGET,
        NEXT_ACTION_WITH_CURRENT_NOISE,
        SINGLE_TARGET_CRITIC,
        MAX_OF_TARGET_CRITICS,
        ACTOR_ON_TARGET_CRITICS,
        ACTOR_ON_ONE_CRITIC,
        ACTOR_WITHOUT_ENTROPY,
        ACTOR_LOSS_IN_CRITIC_STEP,
        TEMPERATURE_ON_ACTOR_GRAPH,
        TEMPERATURE_LOSS_SIGN,
        ALPHA_FORM_TEMPERATURE_LOSS,
        LOG_ALPHA_FORM_TEMPERATURE_LOSS,
        *TARGET_ENTROPY_IGNORED,
        *EPSILON_IN_LOG_DET,
        CRITIC_TARGETS_NOT_UPDATED,
        SOFT_UPDATE_BEFORE_STEP,
        HARD_COPY_INSTEAD_OF_SOFT,
        TAU_SWAPPED,
        *TAU_IGNORED,
    ),
    checks=(
        "both critics trained toward the SAC target min_k Q'_k(s', a') − α log π(a'|s'), a' "
        "from the online actor at next_noise",
        "the actor stepped on mean(α log π(ã|s) − min_k Q_k(s, ã)) at noise, at the updated or "
        "the old critics",
        "log_alpha stepped on the temperature loss alone, at log π of the actor before or after "
        "its step (α fixed where declared)",
        "both critic targets soft-updated with τ from the updated critics",
    ),
    draw_case=draw_sac_case,
    stored_case=stored_sac_case,
    actors=ACTORS,
    delayed=("actor_optimizer", "alpha_optimizer"),
    updates_targets=True,
    continuous=True,
    siblings=("td3",),
)
"""SAC's step."""
