"""Deep Deterministic Policy Gradient (handout §3), composed from :mod:`rlverify.torch`."""

from __future__ import annotations

import math
from typing import Any, ClassVar

import numpy as np
import numpy.typing as npt
import torch

from rlverify import torch as rlt
from rlverify.agents.config import DDPGConfig
from rlverify.agents.continuous import ContinuousAgent
from rlverify.agents.networks import Actor, Critic, clear_gradients, gradients, precision_dtype
from rlverify.agents.noise import ActionNoise, GaussianNoise, NoNoise, OrnsteinUhlenbeckNoise
from rlverify.agents.presets import ddpg_config


class DDPG(ContinuousAgent[DDPGConfig]):
    """DDPG with target actor and critic, experience replay, noise and a random warm-up.

    Each gradient step trains the critic on :func:`rlverify.torch.ddpg_critic_target` with
    :func:`rlverify.torch.critic_loss`, then the actor on :func:`rlverify.torch.actor_loss` (each by
    one ``optimizer.step()`` of its Adam, the gradients clipped by
    :func:`~rlverify.torch.clip_grad_norm` when ``max_grad_norm`` is set), then moves both targets
    by :func:`rlverify.torch.soft_update`. The actor acts in ``[-1, 1]`` per
    dimension; actions are scaled affinely to the env's Box bounds (and the buffer stores the
    normalised ones).

    Args:
        env: a Gymnasium env with a bounded Box action space and a Box observation space, or its id.
        config: hyperparameters; ``None`` takes the preset for the env id, or the defaults.
        seed: seeds the env's first reset, its action space, NumPy and torch generators.
    """

    algo: ClassVar[str] = "ddpg"
    loss_names: ClassVar[tuple[str, ...]] = ("critic_loss", "actor_loss")
    config_class: ClassVar[type[DDPGConfig]] = DDPGConfig

    @staticmethod
    def default_config(env_id: str | None) -> DDPGConfig:
        return ddpg_config(env_id)

    def _build(self) -> None:
        config = self.config
        F, A = self.observation_dim, self.action_dim
        dtype = precision_dtype(config.hidden_precision)
        self.actor = Actor(F, A, config.actor_hidden_sizes, hidden_dtype=dtype)
        self.critic = Critic(F, A, config.critic_hidden_sizes, hidden_dtype=dtype)
        self.actor_target = Actor(F, A, config.actor_hidden_sizes, hidden_dtype=dtype)
        self.critic_target = Critic(F, A, config.critic_hidden_sizes, hidden_dtype=dtype)
        rlt.hard_update(self.actor_target, self.actor)
        rlt.hard_update(self.critic_target, self.critic)
        self.actor_target.requires_grad_(False)
        self.critic_target.requires_grad_(False)
        self.actor_optimizer = torch.optim.Adam(
            self.actor.parameters(), lr=config.actor_learning_rate, fused=True
        )
        self.critic_optimizer = torch.optim.Adam(
            self.critic.parameters(), lr=config.critic_learning_rate, fused=True
        )
        self._critic_parameters = list(self.critic.parameters())
        self._actor_parameters = list(self.actor.parameters())
        # Tensor lists for soft_update, gathered and checked once instead of walking the modules
        # and checking them again every step.
        self._target_pairs = [
            rlt.target_update.check_pairs(
                [*target.parameters(), *target.buffers()],
                [*online.parameters(), *online.buffers()],
            )
            for target, online in (
                (self.actor_target, self.actor),
                (self.critic_target, self.critic),
            )
        ]
        self.noise: ActionNoise
        if config.noise == "ou":
            self.noise = OrnsteinUhlenbeckNoise(
                A, config.noise_sigma, self._np_rng, theta=config.noise_theta, dt=config.noise_dt
            )
        elif config.noise == "gaussian":
            self.noise = GaussianNoise(A, config.noise_sigma, self._np_rng)
        else:
            self.noise = NoNoise(A, 0.0, self._np_rng)

    # -- acting

    def _episode_started(self) -> None:
        self.noise.reset()

    def noise_scale(self, step: int) -> float:
        """``σ`` of the exploration noise at environment step ``step`` (annealed if configured)."""
        config = self.config
        if config.noise_sigma_end is None:
            return config.noise_sigma
        return rlt.linear_schedule(
            config.noise_sigma, config.noise_sigma_end, self._schedule_total, step
        )

    def learning_rate_scale(self, step: int) -> float:
        """The factor on both learning rates at environment step ``step``."""
        fraction = self.config.learning_rate_end_fraction
        if fraction is None:
            return 1.0
        return rlt.linear_schedule(1.0, fraction, self._schedule_total, step)

    def _act(self, observation: npt.NDArray[np.float32], step: int) -> tuple[Any, Any, float]:
        sigma = self.noise_scale(step)
        if step < self.config.learning_starts:
            normalised = self._np_rng.uniform(-1.0, 1.0, size=self.action_dim)
        else:
            with torch.no_grad():
                action = self.actor(torch.from_numpy(observation).unsqueeze(0))[0].numpy()
            self.noise.sigma = sigma
            normalised = np.clip(action + self.noise.sample(), -1.0, 1.0)
        stored = normalised.astype(np.float32)
        return self._to_env(stored), stored, sigma

    def _normalised_greedy(self, observations: npt.NDArray[np.float32]) -> npt.NDArray[Any]:
        with torch.no_grad():
            actions: npt.NDArray[Any] = self.actor(torch.from_numpy(observations)).numpy()
            return actions

    def _exploratory(self, observations: npt.NDArray[np.float32]) -> npt.NDArray[Any]:
        normalised = self._normalised_greedy(observations)
        noisy = np.stack([np.clip(row + self.noise.sample(), -1.0, 1.0) for row in normalised])
        return self.scale_action(noisy).reshape(-1, *self._env_action_shape)

    # -- learning

    def _update(self, step: int) -> tuple[float, ...]:
        config = self.config
        if config.learning_rate_end_fraction is not None:
            scale = self.learning_rate_scale(step)
            for group in self.critic_optimizer.param_groups:
                group["lr"] = config.critic_learning_rate * scale
            for group in self.actor_optimizer.param_groups:
                group["lr"] = config.actor_learning_rate * scale
        batch = self.buffer.sample(config.batch_size, self._np_rng)
        observations = torch.from_numpy(batch.observations)
        actions = torch.from_numpy(batch.actions)
        rewards = torch.from_numpy(batch.rewards)
        next_observations = torch.from_numpy(batch.next_observations)
        terminated = torch.from_numpy(batch.terminated)

        target = rlt.ddpg_critic_target(
            rewards,
            next_observations,
            terminated,
            target_actor=self.actor_target,
            target_critic=self.critic_target,
            gamma=config.gamma,
        )
        critic_value = rlt.critic_loss(self.critic(observations, actions), target)
        value = float(critic_value.item())
        if not math.isfinite(value):
            raise self._diverged("critic loss", value, step)
        clear_gradients(self.critic_optimizer)
        critic_value.backward()
        if config.max_grad_norm is not None:
            rlt.clip_grad_norm(gradients(self._critic_parameters), max_norm=config.max_grad_norm)
        self.critic_optimizer.step()

        policy_value = rlt.actor_loss(observations, actor=self.actor, critic=self.critic)
        actor_value = float(policy_value.item())
        if not math.isfinite(actor_value):
            raise self._diverged("actor loss", actor_value, step)
        clear_gradients(self.actor_optimizer)
        # Into the actor's parameters only: the critic is differentiated through, not trained here,
        # so autograd skips its weight gradients (a third of its backward pass).
        policy_value.backward(inputs=self._actor_parameters)
        if config.max_grad_norm is not None:
            rlt.clip_grad_norm(gradients(self._actor_parameters), max_norm=config.max_grad_norm)
        self.actor_optimizer.step()
        return value, actor_value

    def _update_targets(self) -> None:
        for target_tensors, online_tensors in self._target_pairs:
            rlt.soft_update(target_tensors, online_tensors, tau=self.config.tau)

    # -- checkpoints

    def _module_parts(self) -> dict[str, Any]:
        return {
            "actor": self.actor,
            "critic": self.critic,
            "actor_target": self.actor_target,
            "critic_target": self.critic_target,
            "actor_optimizer": self.actor_optimizer,
            "critic_optimizer": self.critic_optimizer,
            "noise": self.noise,
        }
