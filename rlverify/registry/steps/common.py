"""What every step bug is, and the bugs every algorithm's step can have.

A :class:`StepBug` is the handout's step with one thing changed, written as the :class:`Wiring`
fields it changes; each algorithm's record (``rlverify.registry.steps.<algorithm>``) lists the ones
its step can have, :data:`COMMON_BUGS` (the terminal mask, the reward, γ, the loss) among them. A
:class:`StepContractBug` is found by a check rather than by a formula (:data:`STEP_CONTRACT_BUGS`).

This module uses NumPy only.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Any, TypeVar

from rlverify.registry.steps.wiring import Wiring

__all__ = [
    "COMMON_BUGS",
    "LIBRARIES",
    "STEP_CONTRACT_BUGS",
    "StepBug",
    "StepContractBug",
    "fix_in",
    "library_key",
]

W = TypeVar("W", bound=Wiring)


@dataclass(frozen=True)
class StepBug:
    """One plausible wrong wiring of an update step."""

    bug: str
    title: str
    fix: str
    changes: dict[str, Any] = field(hash=False)
    """The :class:`Wiring` fields this bug changes."""
    fixes: Mapping[str, str] = field(default_factory=dict, hash=False)
    """The fix in a library's own terms, by library (``"stable-baselines3"``, ``"tianshou"``,
    ``"torchrl"``, ``"cleanrl"``), where the general :attr:`fix` is not what a user of that
    library would change."""

    def wiring(self, base: W) -> W:
        """``base`` (the right wiring, with the options the user declared) with this bug in it."""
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
    fixes: Mapping[str, str] = field(default_factory=dict, hash=False)
    """As :attr:`StepBug.fixes`."""


LIBRARIES = ("stable-baselines3", "tianshou", "torchrl", "cleanrl")
"""The libraries a bug's :attr:`StepBug.fixes` may name: what ``check_update(..., library=)``
accepts, and what the adapters of :mod:`rlverify.testing.adapters` declare."""


def library_key(library: str) -> str | None:
    """The ``LIBRARIES`` entry ``library`` names (``"stable-baselines3 2.9.2 (DDPG)"``,
    ``"CleanRL (written out)"``: its first word, in lower case), or ``None``."""
    words = library.split()
    key = words[0].lower() if words else ""
    return key if key in LIBRARIES else None


def fix_in(known: StepBug | StepContractBug, library: str | None) -> str:
    """``known``'s fix in ``library``'s own terms where its record has one, else its fix."""
    return known.fixes.get(library, known.fix) if library is not None else known.fix


_MASK_FIX = (
    "store and use Gymnasium's terminated flag alone: y = r + γ·(1 − terminated)·V(s'); a "
    "time-limit truncation still bootstraps, a terminal state never does"
)

COMMON_BUGS: tuple[StepBug, ...] = (
    StepBug(
        "truncation_as_terminal",
        "treats a time-limit truncation as terminal: the target uses done = terminated or "
        "truncated, so episodes cut by the time limit do not bootstrap",
        _MASK_FIX + " (do not store done = terminated or truncated in the buffer)",
        {"mask": "done"},
        {
            "stable-baselines3": (
                "keep the replay buffer's handle_timeout_termination=True (its default; "
                "replay_buffer_kwargs=dict(handle_timeout_termination=True)): it stores "
                "infos[i]['TimeLimit.truncated'] as a timeout and masks the target with "
                "dones · (1 − timeouts)"
            ),
            "cleanrl": (
                "store terminations alone: rb.add(obs, real_next_obs, actions, rewards, "
                "terminations, infos), not terminations | truncations"
            ),
        },
    ),
    StepBug(
        "terminal_at_limit_bootstraps",
        "bootstraps from a terminal state reached at the time limit: the mask is "
        "1 − (terminated and not truncated)",
        "when both flags are set the transition is terminal: mask with terminated alone",
        {"mask": "terminal_before_limit"},
    ),
    StepBug(
        "truncated_as_terminated",
        "masks the bootstrap with the truncated flag where the terminated flag belongs",
        "use batch.terminated in (1 − terminated)",
        {"mask": "truncated"},
    ),
    StepBug(
        "no_terminal_mask",
        "bootstraps through terminal states: the target has no (1 − terminated) factor",
        "multiply the bootstrap term by (1 − terminated)",
        {"mask": "none"},
    ),
    StepBug(
        "inverted_terminal_mask",
        "inverts the terminal mask: the target bootstraps only from terminal states",
        "bootstrap where terminated is False: (1 − terminated); if your buffer stores a "
        "done_mask = 1 − d, declare it (Conventions(done_mask=True)) or do not invert it again",
        {"mask": "inverted"},
    ),
    StepBug(
        "next_state_is_current",
        "reads the bootstrap value at the current observations s instead of the next ones s'",
        "evaluate the target network on batch.next_observations",
        {"next_states": "current"},
    ),
    StepBug(
        "reward_dropped",
        "leaves the reward out of the target: y = γ·(1 − d)·V(s')",
        "y = r + γ·(1 − d)·V(s')",
        {"reward": "zero"},
    ),
    *(
        StepBug(
            "gamma_ignored",
            f"discounts with a fixed γ = {gamma} instead of the gamma argument",
            "use the gamma the step is given, not a default or an attribute",
            {"gamma": gamma},
        )
        for gamma in (0.99, 0.9, 0.95, 1.0)
    ),
    StepBug(
        "broadcast",
        "a [B, 1] prediction meets a [B] target: the loss averages all B×B pairs (q_i − y_j)²",
        "squeeze the [B, 1] tensor with .squeeze(1) before the loss (F.mse_loss warns about it)",
        {"loss": "broadcast"},
    ),
    StepBug(
        "huber_undeclared",
        "minimises a Huber (smooth L1) loss where the check expects the handout's squared error",
        "if you mean Huber, say so: check_update(..., loss='huber'); otherwise use F.mse_loss",
        {"loss": "huber"},
    ),
    StepBug(
        "mse_where_huber_declared",
        "minimises the squared error although a Huber loss was declared",
        "use F.smooth_l1_loss (Huber with δ = 1), or drop loss='huber' from the check",
        {"loss": "mse"},
    ),
    StepBug(
        "sum_instead_of_mean",
        "sums the squared TD errors over the batch instead of averaging them",
        "use .mean() (F.mse_loss's default reduction)",
        {"loss": "sum"},
    ),
)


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
            "N steps, or, if the step updates it by design, declare how: check_update(..., "
            "target_update=TargetUpdate(tau=0.01)) for a soft update on every call, "
            "TargetUpdate(every=N) for a copy every N calls",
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
            "optimizer_step_altered",
            "makes an optimiser's step() move the parameters otherwise than its settings and the "
            "gradients give (a step hook that scales the gradients or writes the weights, a "
            "replaced step)",
            "leave step() as the optimiser was built: clip the gradients before it "
            "(torch.nn.utils.clip_grad_norm_, declared with Conventions(max_grad_norm=...)) and "
            "change the weights only through it",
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
            {
                "tianshou": (
                    "Tianshou's TD3 tests self._cnt % update_actor_freq == 0 before it increments "
                    "self._cnt, which starts at 0, so its actor steps on the first update: start "
                    "the count at 1 (set algorithm._cnt = 1 before training) for the actor to "
                    "step on update update_actor_freq, then every update_actor_freq updates"
                ),
            },
        ),
        StepContractBug(
            "online_gradient_missing",
            "leaves some trained parameters without a gradient at the optimiser's step",
            "keep the graph from the loss to every parameter of the online network",
        ),
    )
}
"""The step bugs that checks find, by identifier."""
