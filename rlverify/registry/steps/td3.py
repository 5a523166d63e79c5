"""TD3's update step (Fujimoto et al. 2018): the record the kit checks a TD3 step by.

``step(batch, *, actor, critic_1, critic_2, actor_target, critic_1_target, critic_2_target,
actor_optimizer, critic_optimizer, gamma, tau, noise, noise_clip, policy_delay, n_updates)``: the
critic step on the sum of both critics' squared errors to the clipped double-Q target
``y = r + γ(1 − terminated)·min_k Q'_k(s', clip(π'(s') + clip(noise, −c, c), −1, 1))``; then, when
``n_updates % policy_delay == 0``, the actor step on ``−Q_1(s, π(s)).mean()`` and the soft update of
the three targets. A step that declares ``critic_1_optimizer`` and ``critic_2_optimizer`` gets one
optimiser per critic (Tianshou's form). It extends DDPG's record
(:mod:`rlverify.registry.steps.ddpg`): its wiring, some of its bugs. Its networks, optimiser
layouts, wiring and prediction are beside it, in :mod:`rlverify.registry.steps.td3_model`.

This module uses NumPy only.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from hypothesis import strategies as st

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
    stored_networks,
)
from rlverify.registry.steps.common import StepBug
from rlverify.registry.steps.ddpg import (
    ACTOR_LOSS_SIGN,
    ACTOR_ZERO_GRAD,
    CRITIC_ZERO_GRAD,
    TARGET_USES_ONLINE_ACTOR,
    TARGET_USES_ONLINE_NETWORKS,
    TARGETS_NOT_UPDATED,
    TAU_IGNORED,
)
from rlverify.registry.steps.record import StepAlgorithm, with_common
from rlverify.registry.steps.td3_model import (
    ACTORS,
    FORMS,
    NETWORKS,
    TARGETS,
    TD3Wiring,
    predict_td3_call,
)
from rlverify.registry.strategies import float_arrays, floats

__all__ = ["TD3", "TD3Wiring", "predict_td3_call"]

STORED_NOISE_CLIP = 0.3
"""The noise bound of a stored batch's case (its noise is drawn in [-1, 1], so some of it is
clipped); its policy delay is 2, so that the second of the two calls updates the actor."""


_SMOOTHING_FIX = (
    "smooth the target action as TD3 does: (actor_target(s') + noise.clamp(-noise_clip, "
    "noise_clip)).clamp(-1, 1)"
)

SINGLE_TARGET_CRITIC = StepBug(
    "single_target_critic",
    "bootstraps from the first target critic alone: the target has no minimum over the two "
    "target critics (clipped double-Q learning is missing)",
    "y = r + γ·(1 − terminated)·torch.min(critic_1_target(s', a'), critic_2_target(s', a'))",
    {"twin": "first"},
)

MAX_OF_TARGET_CRITICS = StepBug(
    "max_of_target_critics",
    "bootstraps from the larger of the two target critics (max where min belongs)",
    "use torch.min of the two target critics' values, not torch.max",
    {"twin": "max"},
)

OWN_TARGET_CRITIC = StepBug(
    "own_target_critic",
    "trains each critic toward its own target critic: y_1 from critic_1_target, y_2 from "
    "critic_2_target, with no minimum between them (two DDPG critics, not clipped double-Q)",
    "compute one target y = r + γ·(1 − terminated)·min(critic_1_target(s', a'), "
    "critic_2_target(s', a')) and regress both critics on it",
    {"twin": "own"},
)

NOISE_NOT_CLIPPED = StepBug(
    "noise_not_clipped",
    "adds the smoothing noise to the target action without clipping it to [−noise_clip, "
    "noise_clip]",
    _SMOOTHING_FIX,
    {"smoothing": "unclipped"},
)

NOISE_CLIP_IGNORED: tuple[StepBug, ...] = tuple(
    StepBug(
        "noise_clip_ignored",
        f"clips the smoothing noise at a fixed {clip} instead of the noise_clip argument",
        "use the noise_clip the step is given, not a default or an attribute",
        {"noise_clip": clip},
    )
    for clip in (0.5, 0.2, 0.3, 1.0)
)

TARGET_ACTION_NOT_CLIPPED = StepBug(
    "target_action_not_clipped",
    "does not clip the smoothed target action to the action bounds [−1, 1] (AgileRL's TD3 "
    "and DDPG until their pull request #240)",
    _SMOOTHING_FIX,
    {"action_clip": False},
    {
        "tianshou": (
            "Tianshou's TD3._target_q_compute_action adds the clipped noise to the lagged actor's "
            "action and returns the sum unclipped: override it to return (act_ + noise).clamp(-1, "
            "1), or clip to the action space's bounds"
        ),
    },
)

NO_TARGET_SMOOTHING = StepBug(
    "no_target_smoothing",
    "leaves the smoothing noise out of the target action: y uses π'(s') itself",
    _SMOOTHING_FIX + "; noise is the kit's draw of σ·N(0, 1)",
    {"smoothing": "none"},
)

SECOND_CRITIC_NOT_TRAINED = StepBug(
    "second_critic_not_trained",
    "trains only the first critic: the critic loss leaves out the second critic's (RLlib's "
    "twin-Q DDPG, its TD3, before ray pull request #4108)",
    "critic_loss = F.mse_loss(critic_1(s, a), y) + F.mse_loss(critic_2(s, a), y)",
    {"train_critic_2": False},
)

ACTOR_ON_SECOND_CRITIC = StepBug(
    "actor_on_second_critic",
    "trains the actor on the second critic: −Q_2(s, π(s)) instead of −Q_1(s, π(s))",
    "actor_loss = -critic_1(observations, actor(observations)).mean()",
    {"actor_critic": "second"},
)

ACTOR_ON_MIN_CRITIC = StepBug(
    "actor_on_min_critic",
    "trains the actor on min(Q_1, Q_2)(s, π(s)); TD3 ascends Q_1 alone",
    "actor_loss = -critic_1(observations, actor(observations)).mean()",
    {"actor_critic": "min"},
)

TARGETS_UPDATED_EVERY_CALL = StepBug(
    "targets_updated_every_call",
    "soft-updates the targets on every call, not only on the delayed calls with the actor",
    "move the soft update inside `if n_updates % policy_delay == 0:`, after the actor step",
    {"delayed_targets": False},
)

CRITIC_2_TARGET_NOT_UPDATED = StepBug(
    "critic_2_target_not_updated",
    "soft-updates the actor's and the first critic's targets but not the second critic's",
    "soft-update critic_2_target from critic_2 as well",
    {"critic_2_target": False},
)

CRITIC_K_ZERO_GRAD: tuple[StepBug, ...] = tuple(
    StepBug(
        "missing_zero_grad",
        f"never clears critic_{k}'s gradients (one optimiser per critic): each of its steps "
        "applies this batch's gradient plus what .grad held from the previous call",
        f"call critic_{k}_optimizer.zero_grad() right before critic_{k}'s backward()",
        {"accumulate": {f"critic_{k}_optimizer"}},
    )
    for k in (1, 2)
)


def draw_td3_case(draw: st.DrawFn, shape: Shape) -> StepCase:
    """A TD3 case: policy delay 2 (SB3's and CleanRL's default), 1 or 3, and twice that many calls,
    so that the actor and the targets update twice and stay put in between; smoothing noise in
    [-2, 2] against a bound ``c`` in (0, 1], so that noise beyond the bound and smoothed actions
    beyond [-1, 1] both occur."""
    B, F, hidden = shape.batch, shape.features, shape.hidden
    A = draw(st.integers(1, 2))
    delay = draw(st.sampled_from([2, 1, 3]))
    calls = 2 * delay
    seeds = draw(distinct_seeds(6))
    actors = [seeded_mlp(s, [F, *hidden, A], output_activation="tanh") for s in seeds[:2]]
    critics = [seeded_mlp(s, [F + A, *hidden, 1], state_features=F) for s in seeds[2:]]
    networks = {
        "actor": actors[0],
        "critic_1": critics[0],
        "critic_2": critics[1],
        "actor_target": actors[1],
        "critic_1_target": critics[2],
        "critic_2_target": critics[3],
    }
    drawn = tuple(draw(batches(B, F, actions=None, action_dim=A)) for _ in range(calls))
    noises = tuple(draw(float_arrays((B, A), -2.0, 2.0)) for _ in range(calls))
    tau = draw(coefficients())
    noise_clip = draw(st.one_of(st.just(0.5), floats(0.05, 1.0)))
    return StepCase(
        "td3",
        drawn,
        networks,
        draw(coefficients()),
        tau,
        noises=noises,
        noise_clip=noise_clip,
        policy_delay=delay,
    )


def stored_td3_case(arrays: BatchArrays) -> StepCase:
    """The case a stored batch of continuous transitions is judged on, called twice with policy
    delay 2."""
    F, A = arrays.observations.shape[1], arrays.actions.shape[1]
    actor, critic = [F, STORED_WIDTH, A], [F + A, STORED_WIDTH, 1]
    layers = {
        "actor": actor,
        "critic_1": critic,
        "critic_2": critic,
        "actor_target": actor,
        "critic_1_target": critic,
        "critic_2_target": critic,
    }
    networks = stored_networks(layers, actors=ACTORS, features=F)
    rng = np.random.default_rng(7)
    noise = np.round(rng.uniform(-1.0, 1.0, (arrays.size, A)) * GRID) / GRID
    return StepCase(
        "td3",
        (arrays, arrays),
        networks,
        STORED_GAMMA,
        STORED_TAU,
        noises=(noise, noise),
        noise_clip=STORED_NOISE_CLIP,
        policy_delay=2,
    )


def keywords(case: StepCase, index: int) -> Mapping[str, Any]:
    """γ, τ, the noise bound and the delay; the call's smoothing noise and its update count (from
    1, as Stable-Baselines3's ``_n_updates``)."""
    assert case.noises is not None
    return {
        "gamma": case.gamma,
        "tau": case.tau,
        "noise_clip": case.noise_clip,
        "policy_delay": case.policy_delay,
        "noise": case.noises[index],
        "n_updates": index + 1,
    }


TD3 = StepAlgorithm(
    name="td3",
    networks=NETWORKS,
    targets=TARGETS,
    forms=FORMS,
    hyperparameters=("gamma", "tau", "noise", "noise_clip", "policy_delay", "n_updates"),
    keywords=keywords,
    wiring=TD3Wiring,
    predict_call=predict_td3_call,
    bugs=with_common(
        CRITIC_ZERO_GRAD,
        ACTOR_ZERO_GRAD,
        TARGET_USES_ONLINE_ACTOR,
        TARGET_USES_ONLINE_NETWORKS,
        ACTOR_LOSS_SIGN,
        TARGETS_NOT_UPDATED,
        *TAU_IGNORED,
        SINGLE_TARGET_CRITIC,
        MAX_OF_TARGET_CRITICS,
        OWN_TARGET_CRITIC,
        NOISE_NOT_CLIPPED,
        *NOISE_CLIP_IGNORED,
        TARGET_ACTION_NOT_CLIPPED,
        NO_TARGET_SMOOTHING,
        SECOND_CRITIC_NOT_TRAINED,
        ACTOR_ON_SECOND_CRITIC,
        ACTOR_ON_MIN_CRITIC,
        TARGETS_UPDATED_EVERY_CALL,
        CRITIC_2_TARGET_NOT_UPDATED,
        *CRITIC_K_ZERO_GRAD,
    ),
    checks=(
        "both critics trained toward the clipped double-Q target with clipped smoothing noise",
        "the actor stepped on Q_1 and the three targets soft-updated on the calls whose "
        "n_updates is a multiple of policy_delay, and left alone in between",
        "the actor's gradient at the updated or the old critic",
    ),
    draw_case=draw_td3_case,
    stored_case=stored_td3_case,
    actors=ACTORS,
    delayed=("actor_optimizer",),
    updates_targets=True,
    continuous=True,
    siblings=("ddpg", "sac"),
)
"""TD3's step."""
