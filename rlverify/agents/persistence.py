"""An agent's checkpoint document, assembled from its parts' ``state_dict()`` and taken apart
again by their checked loads; what is checked where lives with the part (the buffer, the
generators, the episode, the log, the networks and optimisers, keep-best)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, TypeVar

import gymnasium as gym

from rlverify._version import __version__
from rlverify.agents import checkpoint
from rlverify.agents._env import make_env
from rlverify.agents.config import config_from_dict, config_to_dict
from rlverify.agents.episode import Episode, EpisodeLog
from rlverify.agents.keep_best import KeepBest
from rlverify.errors import CheckpointError, ConfigError

if TYPE_CHECKING:
    from rlverify.agents.base import OffPolicyAgent

AgentT = TypeVar("AgentT", bound="OffPolicyAgent[Any]")

MAX_SEED = 2**32 - 1
"""The largest seed: torch's generators keep 32 bits of a seed, so two seeds that differ by a
multiple of 2**32 would give the same networks; seeds beyond are refused, not folded."""

_DOCUMENT_KEYS = (
    "format", "format_version", "algo", "rlverify_version", "env_id", "seed", "config",
    "counters", "last_losses", "modules", "buffer", "rng", "episode", "log",
)  # fmt: skip
_COUNTER_KEYS = ("num_timesteps", "num_episodes", "num_updates", "schedule_total", "train_seconds")


def payload(agent: OffPolicyAgent[Any]) -> dict[str, Any]:
    """What :meth:`OffPolicyAgent.save` writes."""
    document = {
        "algo": agent.algo,
        "rlverify_version": __version__,
        "env_id": agent.env_id,
        "seed": agent.seed,
        "config": config_to_dict(agent.config),
        "counters": {
            "num_timesteps": agent.num_timesteps,
            "num_episodes": agent.num_episodes,
            "num_updates": agent.num_updates,
            "schedule_total": agent._schedule_total,
            "train_seconds": agent.elapsed_seconds(),
            "train_cpu_seconds": agent.elapsed_cpu_seconds(),
        },
        "last_losses": list(agent._last_losses),
        "modules": agent._modules_state(),
        "buffer": agent.buffer.state_dict(),
        "rng": agent._generators.state_dict(),
        "episode": agent.episode.state_dict(),
        "log": agent.episode_log.state_dict(),
    }
    if agent.keep_best is not None:
        document["keep_best"] = agent.keep_best.state_dict()
    return document


def from_document(
    cls: type[AgentT], document: dict[str, Any], env: gym.Env[Any, Any] | None, where: str
) -> AgentT:
    """A fresh agent of ``cls`` built from the document's config, seed and env, then given the
    rest of the document by :func:`load_document`."""
    fields = checkpoint.FieldReader(where)
    document = fields.mapping(
        document, "the checkpoint", keys=_DOCUMENT_KEYS, optional=("keep_best",)
    )
    fields.text(document["rlverify_version"], "rlverify_version")
    values = fields.mapping(document["config"], "config")
    if not all(isinstance(key, str) for key in values):
        fields.fail("config", "has a key that is not a field name")
    try:
        config = config_from_dict(cls.config_class, values)  # type: ignore[type-var]
    except ConfigError as error:
        fields.fail("config", f"is not a valid {cls.config_class.__name__}: {error}")
    seed = fields.integer(document["seed"], "seed", high=MAX_SEED)
    env_id = document["env_id"]
    if env_id is not None:
        fields.text(env_id, "env_id")
    if env is None:
        if env_id is None:
            raise CheckpointError(f"{where!r} was made on an unregistered env; pass env=")
        if ":" in env_id:
            # gymnasium.make("module:Id") imports module: a file must never choose code to run.
            raise CheckpointError(
                f"{where!r} names the env {env_id!r}, whose module part gymnasium would "
                f"import; a checkpoint never chooses code to run: pass the env yourself "
                f"(load(path, env=...), or the env id on the command line)"
            )
        env = make_env(env_id)
    agent = cls(env, config, seed)
    load_document(agent, document, fields)
    return agent


def load_document(
    agent: OffPolicyAgent[Any], document: dict[str, Any], fields: checkpoint.FieldReader
) -> None:
    """Check every field of ``document`` against this fresh agent, then take it over."""
    counters = fields.mapping(
        document["counters"], "counters", keys=_COUNTER_KEYS, optional=("train_cpu_seconds",)
    )
    timesteps = fields.integer(counters["num_timesteps"], "counters.num_timesteps")
    episodes = fields.integer(counters["num_episodes"], "counters.num_episodes")
    updates = fields.integer(counters["num_updates"], "counters.num_updates")
    schedule = fields.integer(counters["schedule_total"], "counters.schedule_total", low=1)
    seconds = fields.real(counters["train_seconds"], "counters.train_seconds", low=0.0)
    cpu_seconds = fields.real(
        counters.get("train_cpu_seconds", 0.0), "counters.train_cpu_seconds", low=0.0
    )  # absent from files written before it was counted
    losses = fields.sequence(document["last_losses"], "last_losses", len(agent.loss_names))
    last_losses = tuple(fields.real(value, "last_losses", allow_nan=True) for value in losses)

    modules = agent._trained_modules.check_state_dict(document["modules"], fields)
    keep_best = KeepBest.from_state_dict(
        document.get("keep_best"),
        fields,
        every=agent.config.keep_best_every,
        timesteps=timesteps,
        networks=agent._networks_state(),
    )
    space = agent.env.action_space
    discrete = int(space.n) if isinstance(space, gym.spaces.Discrete) else None
    agent.buffer.load_checked(
        document["buffer"], fields, steps=timesteps, discrete_actions=discrete
    )
    log = EpisodeLog.from_state_dict(document["log"], agent.loss_names, episodes, timesteps, fields)
    logged_steps = int(log["step"][-1]) if episodes else 0

    rng = agent._generators.check_state_dict(document["rng"], fields)
    if document["episode"] is None:
        if logged_steps != timesteps:
            fields.fail("episode", f"is missing: {timesteps - logged_steps} steps are unlogged")
    else:
        agent.episode = Episode.from_state_dict(
            document["episode"],
            fields,
            env=agent.env,
            n_losses=len(agent.loss_names),
            length=timesteps - logged_steps,
            reset_seed=agent.seed if episodes == 0 else None,
            observation_dim=agent.observation_dim,
        )
        agent._episode_started_on_load()

    agent._trained_modules.load_state_dict(modules)
    agent.keep_best = keep_best
    agent.num_timesteps = timesteps
    agent.num_episodes = episodes
    agent.num_updates = updates
    agent._schedule_total = schedule
    agent.train_seconds = seconds
    agent.train_cpu_seconds = cpu_seconds
    agent._last_losses = last_losses
    agent.episode_log = log
    agent._generators.load_state_dict(rng, fields)
