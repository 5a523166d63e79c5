"""Keep-best (``keep_best_every``): the best-scoring networks of a run so far, and its scoring."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import torch

from rlverify.agents import _signals, checkpoint
from rlverify.agents.state import check_plain_state

if TYPE_CHECKING:
    from rlverify.agents.base import OffPolicyAgent

KEEP_BEST_SEED = 20_000
"""Keep-best scoring (``keep_best_every``) plays episode ``i`` from ``reset(seed=KEEP_BEST_SEED + i)``,
away from :meth:`OffPolicyAgent.evaluate`'s default seeds 10000-10019, which judge the result."""

_KEYS = ("step", "mean_return", "networks")


@dataclass(frozen=True)
class KeepBest:
    """The best-scoring point of a run with ``keep_best_every`` so far: its step, its score (the
    mean return of ``keep_best_episodes`` deterministic episodes) and a copy of its networks."""

    step: int
    mean_return: float
    networks: dict[str, dict[str, torch.Tensor]]

    def state_dict(self) -> dict[str, Any]:
        return {"step": self.step, "mean_return": self.mean_return, "networks": self.networks}

    @classmethod
    def from_state_dict(
        cls,
        value: Any,
        fields: checkpoint.FieldReader,
        *,
        every: int | None,
        timesteps: int,
        networks: dict[str, dict[str, torch.Tensor]],
    ) -> KeepBest | None:
        """The ``keep_best`` field: present once a run with ``keep_best_every`` has scored (at its
        first multiple of it), with a step already taken and networks shaped like ``networks``."""
        if value is None:
            if every is not None and timesteps >= every:
                fields.fail("keep_best", f"is missing although step {every} was scored")
            return None
        if every is None:
            fields.fail("keep_best", "is there although config.keep_best_every is None")
        best = fields.mapping(value, "keep_best", keys=_KEYS)
        step = fields.integer(best["step"], "keep_best.step", low=1, high=timesteps)
        mean_return = fields.real(best["mean_return"], "keep_best.mean_return")
        saved = fields.mapping(best["networks"], "keep_best.networks", keys=networks)
        for name, fresh in networks.items():
            check_plain_state(saved[name], fresh, f"keep_best.networks.{name}", fields)
        return cls(step, mean_return, {name: dict(saved[name]) for name in networks})


def score_and_keep_best(agent: OffPolicyAgent[Any], episodes: int, total: int) -> None:
    """Score the greedy policy and keep its networks if it is the best so far; at the run's
    last step, put back the best networks. Held against Ctrl-C and SIGTERM (delivered when it is
    done), so the agent is never left between two sets of networks."""
    with _signals.held_signals():
        score, _ = agent.evaluate(episodes, KEEP_BEST_SEED)
        best = agent.keep_best
        if best is None or score >= best.mean_return:
            networks = {
                name: {key: value.detach().clone() for key, value in state.items()}
                for name, state in agent._networks_state().items()
            }
            best = agent.keep_best = KeepBest(agent.num_timesteps, score, networks)
        if agent.num_timesteps == total and best.step != total:
            for name, state in best.networks.items():
                getattr(agent, name).load_state_dict(state)
