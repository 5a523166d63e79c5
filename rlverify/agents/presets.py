"""Tuned hyperparameters for the four handout environments, and defaults for any other.

Every preset trains for a fixed number of steps; none stops early or looks at an evaluation while
training. The regression tier (``tests/regression``: one ``rlverify sweep presets --seeds 0-4``)
checks seeds 0-4 against :data:`THRESHOLDS` (mean of 20 deterministic episodes, reset seeds
10000-10019); the other three presets were also run on seeds 3-7 (MountainCarContinuous-v0 on
3-11), with the returns listed in the agents' closing report, CartPole-v1's on seeds 200-209 (see its
comment).
"""

from __future__ import annotations

from rlverify.agents.config import DDPGConfig, DQNConfig

DQN_PRESETS: dict[str, DQNConfig] = {
    # Soft (Polyak) target updates after every step, a learning rate annealed towards zero, and
    # 128-unit layers. With hard copies every 100 steps (50k steps) the greedy policy fell back to
    # ~230-260 late in the run on two seeds of eight (a slow drift off the track); with 64-unit
    # layers and batches of 64 it collapsed to ~110 on two others. One gradient step (batch 256)
    # every 4 environment steps at 2e-3, for 60k steps, costs ~0.7 ms of CPU per step on the
    # project's loaded two-core VM (the preset before, one step of 128 every step at 5e-4 for 100k
    # steps: 123-207 s of CPU a run). gamma 0.995 and ε ending at 0.05 keep the policy from falling
    # back once it solves: at gamma 0.99 and ε 0.02 seed 4 reached 500, then ended at 357.75; at
    # gamma 0.98 with a Huber loss it fell to ~120 (the cart drifts off the track, a cost too far
    # ahead at 0.98). Seeds 0-4 (`rlverify train --eval-every 2000`, the run a sweep trial makes):
    # 5/5, 500.00 each; unnamed seeds 200-209 (`rlverify sweep dqn CartPole-v1 --eval-every 2000`):
    # 10/10, lowest 483.45. Median time to 475: 30k and 29k steps, 21.8 and 21.0 s of CPU at a load
    # average of 3.5-6.5.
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
        tau=0.005,
        exploration_initial_eps=1.0,
        exploration_final_eps=0.05,
        exploration_fraction=0.1667,
        hidden_sizes=(128, 128),
        double_q=True,
        loss="mse",
        max_grad_norm=10.0,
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
    # Pendulum's preset with gamma 0.99, run for 100k steps with both learning rates falling linearly to
    # a tenth. At 50k steps and a constant rate, seeds 5 and 6 (of 0-7) ended at 88.1 and 88.2: the
    # policy still swings between good and poor as late as step 75k on some seeds (seed 8 fell to -80
    # there). Annealing alone at 50k left seed 1, which first reaches the flag at step 21k, at 61.4;
    # annealing the noise as well stopped exploration (0 on seeds 5 and 6).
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


def dqn_config(env_id: str | None) -> DQNConfig:
    """The tuned preset for ``env_id``, or :class:`DQNConfig`'s defaults for any other env."""
    return DQN_PRESETS.get(env_id or "", DQNConfig())


def ddpg_config(env_id: str | None) -> DDPGConfig:
    """The tuned preset for ``env_id``, or :class:`DDPGConfig`'s defaults for any other env."""
    return DDPG_PRESETS.get(env_id or "", DDPGConfig())


THRESHOLDS: dict[tuple[str, str], float] = {
    ("dqn", "CartPole-v1"): 475.0,
    ("dqn", "Acrobot-v1"): -100.0,
    ("ddpg", "Pendulum-v1"): -200.0,
    ("ddpg", "MountainCarContinuous-v0"): 90.0,
}
"""The mean return over 20 deterministic evaluation episodes each preset must reach (DESIGN.md)."""
