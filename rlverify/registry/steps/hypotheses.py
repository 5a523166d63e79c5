"""Known wiring bugs of whole update steps, as *step hypotheses*.

A function-level check hands a target function one ``terminated`` array and one target network, so
it cannot see the bugs that live between the functions: the flag that was stored, the network that
was passed, the ``zero_grad`` that is missing, the soft update that runs too early. Each hypothesis
here is the handout's step with one such thing changed, written as a :class:`Wiring`; the diagnosis of :func:`rlverify.testing.check_update` names the hypotheses
whose predictions reproduce everything the step did (every applied gradient, every network after
every call) on the failing case and on a dozen more.

Bugs that are not a different formula (no optimiser step, a parameter written outside the
optimiser, the batch modified in place, ...) are found by the checks themselves:
:data:`STEP_CONTRACT_BUGS` names them.

The public trackers where each bug shipped are cited in the docs page "Verify your own update step".

This module uses NumPy only.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from rlverify.registry.steps.cases import Algorithm
from rlverify.registry.steps.model import Wiring

__all__ = ["STEP_BUGS", "STEP_CONTRACT_BUGS", "StepBug", "StepContractBug", "Wiring", "step_bugs"]

DQN: tuple[Algorithm, ...] = ("dqn", "double_dqn")
EVERY: tuple[Algorithm, ...] = ("dqn", "double_dqn", "ddpg", "td3")
ACTOR_CRITIC: tuple[Algorithm, ...] = ("ddpg", "td3")


@dataclass(frozen=True)
class StepBug:
    """One plausible wrong wiring of an update step."""

    bug: str
    title: str
    fix: str
    algorithms: tuple[Algorithm, ...]
    changes: dict[str, Any] = field(hash=False)
    """The :class:`Wiring` fields this bug changes."""

    def wiring(self, base: Wiring) -> Wiring:
        """``base`` (the right wiring, with the options the user declared) with this bug in it."""
        from dataclasses import replace

        changes = dict(self.changes)
        if "accumulate" in changes:
            changes["accumulate"] = frozenset(changes["accumulate"])
        return replace(base, **changes)


@dataclass(frozen=True)
class StepContractBug:
    """A step bug found by a check rather than by a formula."""

    bug: str
    title: str
    fix: str


_MASK_FIX = (
    "store and use Gymnasium's terminated flag alone: y = r + γ·(1 − terminated)·V(s'); a "
    "time-limit truncation still bootstraps, a terminal state never does"
)

_COMMON = [
    StepBug(
        "truncation_as_terminal",
        "treats a time-limit truncation as terminal: the target uses done = terminated or "
        "truncated, so episodes cut by the time limit do not bootstrap",
        _MASK_FIX + " (do not store done = terminated or truncated in the buffer)",
        EVERY,
        {"mask": "done"},
    ),
    StepBug(
        "terminal_at_limit_bootstraps",
        "bootstraps from a terminal state reached at the time limit: the mask is "
        "1 − (terminated and not truncated)",
        "when both flags are set the transition is terminal: mask with terminated alone",
        EVERY,
        {"mask": "terminal_before_limit"},
    ),
    StepBug(
        "truncated_as_terminated",
        "masks the bootstrap with the truncated flag where the terminated flag belongs",
        "use batch.terminated in (1 − terminated)",
        EVERY,
        {"mask": "truncated"},
    ),
    StepBug(
        "no_terminal_mask",
        "bootstraps through terminal states: the target has no (1 − terminated) factor",
        "multiply the bootstrap term by (1 − terminated)",
        EVERY,
        {"mask": "none"},
    ),
    StepBug(
        "inverted_terminal_mask",
        "inverts the terminal mask: the target bootstraps only from terminal states",
        "bootstrap where terminated is False: (1 − terminated); if your buffer stores a "
        "done_mask = 1 − d, declare it (Conventions(done_mask=True)) or do not invert it again",
        EVERY,
        {"mask": "inverted"},
    ),
    StepBug(
        "next_state_is_current",
        "reads the bootstrap value at the current observations s instead of the next ones s'",
        "evaluate the target network on batch.next_observations",
        EVERY,
        {"next_states": "current"},
    ),
    StepBug(
        "reward_dropped",
        "leaves the reward out of the target: y = γ·(1 − d)·V(s')",
        "y = r + γ·(1 − d)·V(s')",
        EVERY,
        {"reward": "zero"},
    ),
    *(
        StepBug(
            "gamma_ignored",
            f"discounts with a fixed γ = {gamma} instead of the gamma argument",
            "use the gamma the step is given, not a default or an attribute",
            EVERY,
            {"gamma": gamma},
        )
        for gamma in (0.99, 0.9, 0.95, 1.0)
    ),
    StepBug(
        "broadcast",
        "a [B, 1] prediction meets a [B] target: the loss averages all B×B pairs (q_i − y_j)²",
        "squeeze the [B, 1] tensor with .squeeze(1) before the loss (F.mse_loss warns about it)",
        EVERY,
        {"loss": "broadcast"},
    ),
    StepBug(
        "huber_undeclared",
        "minimises a Huber (smooth L1) loss where the check expects the handout's squared error",
        "if you mean Huber, say so: check_update(..., loss='huber'); otherwise use F.mse_loss",
        EVERY,
        {"loss": "huber"},
    ),
    StepBug(
        "mse_where_huber_declared",
        "minimises the squared error although a Huber loss was declared",
        "use F.smooth_l1_loss (Huber with δ = 1), or drop loss='huber' from the check",
        EVERY,
        {"loss": "mse"},
    ),
    StepBug(
        "sum_instead_of_mean",
        "sums the squared TD errors over the batch instead of averaging them",
        "use .mean() (F.mse_loss's default reduction)",
        EVERY,
        {"loss": "sum"},
    ),
]

_DQN = [
    StepBug(
        "missing_zero_grad",
        "never clears the gradients: each optimizer.step() applies this batch's gradient plus "
        "everything left in .grad by the previous call",
        "call optimizer.zero_grad() before loss.backward()",
        DQN,
        {"accumulate": {"optimizer"}},
    ),
    StepBug(
        "target_from_online_network",
        "computes the target with the online network instead of the target network",
        "evaluate next_observations with target_network, under torch.no_grad()",
        ("dqn",),
        {"evaluator": "online"},
    ),
    StepBug(
        "target_with_gradient",
        "computes the target with the online network and back-propagates through it: the "
        "semi-gradient becomes a full gradient",
        "compute the target with target_network under torch.no_grad() (or .detach() it)",
        DQN,
        {"evaluator": "online", "target_gradient": True},
    ),
    StepBug(
        "selects_with_target_network",
        "picks the next action with the target network: that is DQN's target, not Double DQN's",
        "argmax over q_network(next_observations), valued by target_network",
        ("double_dqn",),
        {"selector": "target_next"},
    ),
    StepBug(
        "selects_at_current_state",
        "picks the bootstrap action by the online network at the current observations s "
        "instead of the next ones s'",
        "argmax over q_network(batch.next_observations)",
        ("double_dqn",),
        {"selector": "online_current"},
    ),
    StepBug(
        "evaluates_with_online_network",
        "values the picked next action with the online network instead of the target network",
        "value the action with target_network(next_observations)",
        ("double_dqn",),
        {"evaluator": "online"},
    ),
    StepBug(
        "argmax_as_max",
        "bootstraps from the index of the best next action (argmax) instead of its value (max)",
        "use .max(dim=1).values, not .argmax(dim=1)",
        DQN,
        {"value": "argmax"},
    ),
    StepBug(
        "global_max",
        "bootstraps every row from one maximum over the whole batch (.max() without a dim)",
        "take the maximum over actions only: .max(dim=1).values",
        DQN,
        {"value": "global_max"},
    ),
    StepBug(
        "max_instead_of_taken",
        "regresses the maximum Q over actions toward the target instead of Q of the action taken",
        "gather the taken action: q_network(obs).gather(1, actions.unsqueeze(1)).squeeze(1)",
        DQN,
        {"prediction": "max"},
    ),
    StepBug(
        "hard_copy_every_step",
        "copies the online network into the target network at every step",
        "leave the target network alone in the gradient step; copy it every N steps, outside",
        DQN,
        {"dqn_target": "hard"},
    ),
]

_DDPG = [
    StepBug(
        "missing_zero_grad",
        "never clears the critic's gradients: each critic step applies this batch's gradient plus "
        "what .grad held from the previous call (the actor loss's backward writes there too)",
        "call critic_optimizer.zero_grad() right before critic_loss.backward()",
        ACTOR_CRITIC,
        {"accumulate": {"critic_optimizer"}},
    ),
    StepBug(
        "missing_zero_grad",
        "never clears the actor's gradients: each actor step applies this batch's gradient plus "
        "the previous call's",
        "call actor_optimizer.zero_grad() right before actor_loss.backward()",
        ACTOR_CRITIC,
        {"accumulate": {"actor_optimizer"}},
    ),
    StepBug(
        "target_uses_online_actor",
        "computes the critic's target with the online actor: Q'(s', π(s')) instead of "
        "Q'(s', π'(s'))",
        "use actor_target(next_observations) in the target",
        ACTOR_CRITIC,
        {"target_actor": "online"},
    ),
    StepBug(
        "no_target_actor",
        "has no target actor: the critic's target uses the online actor, and only the critic's "
        "target is soft-updated (TorchRL's DDPGLoss with its default delay_actor=False)",
        "keep a target actor, use it in the target and soft-update it (TorchRL: "
        "DDPGLoss(..., delay_actor=True), as TorchRL's own DDPG script does)",
        ("ddpg",),
        {"target_actor": "online", "soft": "critic_only"},
    ),
    StepBug(
        "target_uses_online_critic",
        "computes the critic's target with the online critic instead of the target critic",
        "use critic_target(next_observations, actor_target(next_observations)), under no_grad",
        ("ddpg",),
        {"target_critic": "online"},
    ),
    StepBug(
        "target_uses_online_networks",
        "computes the critic's target with the online actor and the online critic",
        "use actor_target and critic_target in the target, under torch.no_grad()",
        ACTOR_CRITIC,
        {"target_actor": "online", "target_critic": "online"},
    ),
    StepBug(
        "target_with_gradient",
        "computes the critic's target with the online critic and back-propagates through it",
        "compute the target with critic_target under torch.no_grad()",
        ("ddpg",),
        {"target_critic": "online", "target_gradient": True},
    ),
    StepBug(
        "actor_loss_in_critic_step",
        "the actor loss's gradient reaches the critic's step (one backward of a summed loss, or "
        "the actor's backward before critic_optimizer.step())",
        "step the critic on its own loss; before the actor's backward, freeze the critic "
        "(requires_grad_(False)) or zero its gradients before its next step",
        ("ddpg",),
        {"actor_into_critic": True},
    ),
    StepBug(
        "actor_at_buffer_actions",
        "evaluates the actor loss at the batch's actions instead of the actor's π(s): no "
        "gradient reaches the actor",
        "actor_loss = -critic(observations, actor(observations)).mean()",
        ("ddpg",),
        {"actor_actions": "buffer"},
    ),
    StepBug(
        "actor_loss_sign",
        "minimises +mean Q: the actor descends the critic instead of ascending it",
        "actor_loss = -critic(observations, actor(observations)).mean()",
        ACTOR_CRITIC,
        {"actor_sign": -1.0},
    ),
    StepBug(
        "soft_update_before_step",
        "soft-updates the targets before the optimiser steps, from the old online weights",
        "soft-update both targets last, after critic_optimizer.step() and actor_optimizer.step()",
        ("ddpg",),
        {"soft": "before"},
    ),
    StepBug(
        "actor_target_not_updated",
        "soft-updates the critic's target but not the actor's",
        "soft-update actor_target from actor as well",
        ("ddpg",),
        {"soft": "critic_only"},
    ),
    StepBug(
        "critic_target_not_updated",
        "soft-updates the actor's target but not the critic's",
        "soft-update critic_target from critic as well",
        ("ddpg",),
        {"soft": "actor_only"},
    ),
    StepBug(
        "targets_not_updated",
        "updates neither target network",
        "end the step with a soft update of actor_target and critic_target",
        ACTOR_CRITIC,
        {"soft": "none"},
    ),
    StepBug(
        "hard_copy_instead_of_soft",
        "copies the online networks into the targets instead of blending them by τ",
        "θ' ← τ·θ + (1 − τ)·θ', e.g. target_param.lerp_(param, tau)",
        ("ddpg",),
        {"soft": "hard"},
    ),
    StepBug(
        "tau_swapped",
        "swaps τ and 1 − τ in the soft update: the target moves almost all the way",
        "θ' ← τ·θ + (1 − τ)·θ', with τ on the online parameters",
        ("ddpg",),
        {"soft": "swapped"},
    ),
    *(
        StepBug(
            "tau_ignored",
            f"soft-updates with a fixed τ = {tau} instead of the tau argument",
            "use the tau the step is given, not a default or an attribute (self.tau)",
            ACTOR_CRITIC,
            {"tau": tau},
        )
        for tau in (0.005, 0.001, 0.01, 0.02, 0.05, 0.1)
    ),
    StepBug(
        "soft_update_into_online",
        "writes the blend τ·θ + (1 − τ)·θ' into the online networks instead of the targets",
        "write into the target's tensors; check the argument order of your soft update "
        "(Stable-Baselines3's polyak_update takes the online parameters first)",
        ("ddpg",),
        {"soft": "into_online"},
    ),
]


_SMOOTHING_FIX = (
    "smooth the target action as TD3 does: (actor_target(s') + noise.clamp(-noise_clip, "
    "noise_clip)).clamp(-1, 1)"
)

_TD3 = [
    StepBug(
        "single_target_critic",
        "bootstraps from the first target critic alone: the target has no minimum over the two "
        "target critics (clipped double-Q learning is missing)",
        "y = r + γ·(1 − terminated)·torch.min(critic_1_target(s', a'), critic_2_target(s', a'))",
        ("td3",),
        {"twin": "first"},
    ),
    StepBug(
        "max_of_target_critics",
        "bootstraps from the larger of the two target critics (max where min belongs)",
        "use torch.min of the two target critics' values, not torch.max",
        ("td3",),
        {"twin": "max"},
    ),
    StepBug(
        "own_target_critic",
        "trains each critic toward its own target critic: y_1 from critic_1_target, y_2 from "
        "critic_2_target, with no minimum between them (two DDPG critics, not clipped double-Q)",
        "compute one target y = r + γ·(1 − terminated)·min(critic_1_target(s', a'), "
        "critic_2_target(s', a')) and regress both critics on it",
        ("td3",),
        {"twin": "own"},
    ),
    StepBug(
        "noise_not_clipped",
        "adds the smoothing noise to the target action without clipping it to [−noise_clip, "
        "noise_clip]",
        _SMOOTHING_FIX,
        ("td3",),
        {"smoothing": "unclipped"},
    ),
    *(
        StepBug(
            "noise_clip_ignored",
            f"clips the smoothing noise at a fixed {clip} instead of the noise_clip argument",
            "use the noise_clip the step is given, not a default or an attribute",
            ("td3",),
            {"noise_clip": clip},
        )
        for clip in (0.5, 0.2, 0.3, 1.0)
    ),
    StepBug(
        "target_action_not_clipped",
        "does not clip the smoothed target action to the action bounds [−1, 1] (AgileRL's TD3 "
        "and DDPG until their pull request #240)",
        _SMOOTHING_FIX,
        ("td3",),
        {"action_clip": False},
    ),
    StepBug(
        "no_target_smoothing",
        "leaves the smoothing noise out of the target action: y uses π'(s') itself",
        _SMOOTHING_FIX + "; noise is the kit's draw of σ·N(0, 1)",
        ("td3",),
        {"smoothing": "none"},
    ),
    StepBug(
        "second_critic_not_trained",
        "trains only the first critic: the critic loss leaves out the second critic's (RLlib's "
        "twin-Q DDPG, its TD3, before ray pull request #4108)",
        "critic_loss = F.mse_loss(critic_1(s, a), y) + F.mse_loss(critic_2(s, a), y)",
        ("td3",),
        {"train_critic_2": False},
    ),
    StepBug(
        "actor_on_second_critic",
        "trains the actor on the second critic: −Q_2(s, π(s)) instead of −Q_1(s, π(s))",
        "actor_loss = -critic_1(observations, actor(observations)).mean()",
        ("td3",),
        {"actor_critic": "second"},
    ),
    StepBug(
        "actor_on_min_critic",
        "trains the actor on min(Q_1, Q_2)(s, π(s)); TD3 ascends Q_1 alone",
        "actor_loss = -critic_1(observations, actor(observations)).mean()",
        ("td3",),
        {"actor_critic": "min"},
    ),
    StepBug(
        "targets_updated_every_call",
        "soft-updates the targets on every call, not only on the delayed calls with the actor",
        "move the soft update inside `if n_updates % policy_delay == 0:`, after the actor step",
        ("td3",),
        {"delayed_targets": False},
    ),
    StepBug(
        "critic_2_target_not_updated",
        "soft-updates the actor's and the first critic's targets but not the second critic's",
        "soft-update critic_2_target from critic_2 as well",
        ("td3",),
        {"soft": "not_critic_2"},
    ),
    *(
        StepBug(
            "missing_zero_grad",
            f"never clears critic_{k}'s gradients (one optimiser per critic): each of its steps "
            "applies this batch's gradient plus what .grad held from the previous call",
            f"call critic_{k}_optimizer.zero_grad() right before critic_{k}'s backward()",
            ("td3",),
            {"accumulate": {f"critic_{k}_optimizer"}},
        )
        for k in (1, 2)
    ),
]

STEP_BUGS: tuple[StepBug, ...] = (*_DQN, *_DDPG, *_TD3, *_COMMON)
"""Every step hypothesis, in the order the diagnosis lists them."""


def step_bugs(algorithm: Algorithm, base: Wiring) -> list[StepBug]:
    """The hypotheses that apply to ``algorithm``'s step and differ from the ``base`` wiring."""
    return [bug for bug in STEP_BUGS if algorithm in bug.algorithms and bug.wiring(base) != base]


STEP_CONTRACT_BUGS: dict[str, StepContractBug] = {
    bug.bug: bug
    for bug in (
        StepContractBug(
            "signature",
            "the step does not take the arguments of the step contract",
            "write a two-line adapter (shown below) or rename the parameters",
        ),
        StepContractBug(
            "crash",
            "raises on a valid batch",
            "run the minimal case below by hand; [B] against [B, 1] shapes are a common cause",
        ),
        StepContractBug(
            "no_optimizer_step",
            "does not call this optimiser's step(): the network it owns is not trained",
            "call optimizer.step() after loss.backward(), on the optimiser the step is given (an "
            "optimiser created inside the step loses its state at every call)",
        ),
        StepContractBug(
            "extra_optimizer_step",
            "calls this optimiser's step() more than once per update",
            "one zero_grad(), backward() and step() per optimiser and update",
        ),
        StepContractBug(
            "another_optimizer",
            "steps an optimiser the step was not given",
            "use the optimisers passed to the step; a target network needs no optimiser",
        ),
        StepContractBug(
            "online_written_outside_step",
            "writes the online network's parameters outside its optimiser's step()",
            "only the optimiser changes the online weights; check the argument order of your "
            "soft update",
        ),
        StepContractBug(
            "target_changed",
            "changes the target network during a DQN gradient step",
            "a DQN step trains the online network only; update the target outside it, every "
            "N steps",
        ),
        StepContractBug(
            "modifies_batch",
            "modifies the batch's tensors in place",
            "work on new tensors (unsqueeze, not unsqueeze_; r = r + …, not r += …)",
        ),
        StepContractBug(
            "optimizer_settings_changed",
            "changes an optimiser's settings (learning rate, momentum, ...) inside the step",
            "set the learning rate outside the update step (a schedule belongs to the loop)",
        ),
        StepContractBug(
            "policy_delay_ignored",
            "updates the actor (and the targets) on every call: TD3's policy delay is missing",
            "step the actor and soft-update the targets only when n_updates % policy_delay == 0",
        ),
        StepContractBug(
            "policy_delay_miscounted",
            "updates the actor on the wrong calls: the policy delay is counted differently",
            "count the updates from 1 (Stable-Baselines3's _n_updates, incremented before the "
            "check) and use the policy_delay argument: n_updates % policy_delay == 0",
        ),
        StepContractBug(
            "online_gradient_missing",
            "leaves some trained parameters without a gradient at the optimiser's step",
            "keep the graph from the loss to every parameter of the online network",
        ),
    )
}
"""The step bugs that checks find, by identifier."""
