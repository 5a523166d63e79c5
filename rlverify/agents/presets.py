"""Tuned hyperparameters for the four handout environments, and defaults for any other.

Every preset trains for a fixed number of steps, and none stops early. CartPole-v1's scores its own
greedy policy while it trains and ends with its best networks (``keep_best_every``), on reset seeds
20000 and up; no preset sees the evaluation that judges it (reset seeds 10000-10019). The
regression tier (``tests/regression``: one ``rlverify sweep presets --seeds 0-4``) checks seeds 0-4
against :data:`THRESHOLDS` (mean of 20 deterministic episodes, reset seeds 10000-10019); the other
seeds each preset was run on are listed with their returns in the docs (evidence:
docs/presets.md).
"""

from __future__ import annotations

from rlverify.agents.config import DDPGConfig, DQNConfig, SACConfig

DQN_PRESETS: dict[str, DQNConfig] = {
    # Soft target updates, an annealed learning rate and keep-best, because late fall-backs from
    # 500 were not removed by any setting tried and keep-best ends on the networks before them
    # (evidence: docs/presets.md).
    "CartPole-v1": DQNConfig(
        total_timesteps=60_000,
        learning_rate=2e-3,
        learning_rate_end=1e-5,
        buffer_size=100_000,
        batch_size=256,
        gamma=0.995,
        learning_starts=1_000,
        train_freq=4,
        gradient_steps=1,
        target_update_interval=1,
        tau=0.01,
        exploration_initial_eps=1.0,
        exploration_final_eps=0.1,
        exploration_fraction=0.1667,
        hidden_sizes=(128, 128),
        double_q=True,
        loss="mse",
        max_grad_norm=10.0,
        keep_best_every=5_000,
        keep_best_episodes=10,
    ),
    "Acrobot-v1": DQNConfig(
        total_timesteps=100_000,
        learning_rate=6.3e-4,
        learning_rate_end=1e-5,
        buffer_size=100_000,
        batch_size=128,
        gamma=0.99,
        learning_starts=1_000,
        train_freq=4,
        gradient_steps=2,
        target_update_interval=250,
        tau=1.0,
        exploration_initial_eps=1.0,
        exploration_final_eps=0.05,
        exploration_fraction=0.12,
        hidden_sizes=(128, 128),
        double_q=True,
        loss="mse",
        max_grad_norm=10.0,
    ),
}

DDPG_PRESETS: dict[str, DDPGConfig] = {
    "Pendulum-v1": DDPGConfig(
        total_timesteps=15_000,
        actor_learning_rate=1e-3,
        critic_learning_rate=1e-3,
        buffer_size=100_000,
        batch_size=128,
        gamma=0.98,
        tau=0.005,
        learning_starts=1_000,
        actor_hidden_sizes=(64, 64),
        critic_hidden_sizes=(64, 64),
        noise="ou",
        noise_sigma=0.5,
    ),
    # Pendulum's preset with gamma 0.99, run longer with annealed learning rates, because shorter or
    # constant-rate runs still swung between good and poor late on some seeds (evidence:
    # docs/presets.md).
    "MountainCarContinuous-v0": DDPGConfig(
        total_timesteps=100_000,
        actor_learning_rate=1e-3,
        critic_learning_rate=1e-3,
        learning_rate_end_fraction=0.1,
        buffer_size=100_000,
        batch_size=128,
        gamma=0.99,
        tau=0.005,
        learning_starts=1_000,
        actor_hidden_sizes=(64, 64),
        critic_hidden_sizes=(64, 64),
        noise="ou",
        noise_sigma=0.5,
    ),
}

SAC_PRESETS: dict[str, SACConfig] = {
    "Pendulum-v1": SACConfig(
        total_timesteps=15_000,
        actor_learning_rate=1e-3,
        critic_learning_rate=1e-3,
        alpha_learning_rate=1e-3,
        buffer_size=100_000,
        batch_size=256,
        gamma=0.99,
        tau=0.005,
        learning_starts=1_000,
        actor_hidden_sizes=(64, 64),
        critic_hidden_sizes=(64, 64),
    ),
}


def dqn_config(env_id: str | None) -> DQNConfig:
    """The tuned preset for ``env_id``, or :class:`DQNConfig`'s defaults for any other env."""
    return DQN_PRESETS.get(env_id or "", DQNConfig())


def ddpg_config(env_id: str | None) -> DDPGConfig:
    """The tuned preset for ``env_id``, or :class:`DDPGConfig`'s defaults for any other env."""
    return DDPG_PRESETS.get(env_id or "", DDPGConfig())


def sac_config(env_id: str | None) -> SACConfig:
    """The tuned preset for ``env_id``, or :class:`SACConfig`'s defaults for any other env."""
    return SAC_PRESETS.get(env_id or "", SACConfig())


THRESHOLDS: dict[tuple[str, str], float] = {
    ("dqn", "CartPole-v1"): 475.0,
    ("dqn", "Acrobot-v1"): -100.0,
    ("ddpg", "Pendulum-v1"): -200.0,
    ("ddpg", "MountainCarContinuous-v0"): 90.0,
}
"""The mean return over 20 deterministic evaluation episodes each preset must reach (DESIGN.md)."""

SAC_THRESHOLDS: dict[tuple[str, str], float] = {
    ("sac", "Pendulum-v1"): -200.0,
}
"""SAC's preset held to DDPG's Pendulum-v1 threshold. Kept apart from :data:`THRESHOLDS`, which is
the regression tier's list (``rlverify sweep presets``): SAC is checked on its own seeds, not in
that tier."""


def threshold(algo: str, env_id: str) -> float | None:
    """The threshold of ``algo``'s preset for ``env_id``, or ``None`` where there is none."""
    return THRESHOLDS.get((algo, env_id), SAC_THRESHOLDS.get((algo, env_id)))
