"""Soft actor-critic (Haarnoja et al. 2018), composed from :mod:`rlverify.torch`."""

from __future__ import annotations

import math
from typing import Any, ClassVar

import numpy as np
import numpy.typing as npt
import torch
from torch import nn

from rlverify import torch as rlt
from rlverify.agents.config import SACConfig
from rlverify.agents.continuous import ContinuousAgent
from rlverify.agents.networks import (
    Critic,
    GaussianActor,
    clear_gradients,
    gradients,
    precision_dtype,
)
from rlverify.agents.presets import sac_config

__all__ = ["SAC", "Temperature"]


class Temperature(nn.Module):
    """The learnt temperature: one 0-d parameter ``log α``, the tensor the temperature's optimiser
    steps (a module, so that checkpoints and the all-or-nothing step hold it like the networks)."""

    def __init__(self, initial_alpha: float) -> None:
        super().__init__()
        self.log_alpha = nn.Parameter(torch.tensor(math.log(initial_alpha), dtype=torch.float32))

    def alpha(self) -> float:
        """``α = exp(log α)`` as a number (no gradient)."""
        return float(self.log_alpha.detach().exp().item())


class SAC(ContinuousAgent[SACConfig]):
    """SAC with two critics and their soft-updated targets, a squashed Gaussian actor and a learnt
    (or fixed) temperature, experience replay and a random warm-up.

    Each gradient step draws the reparameterisation noise of the batch (``noise``) and of its next
    states (``next_noise``) from the agent's torch generator, then, in Stable-Baselines3's order:

    1. the temperature: :func:`rlverify.torch.sac_temperature_loss` on the log-densities that
       :func:`rlverify.torch.squashed_gaussian` gives the actor's output at ``noise``, one step of
       its Adam (skipped when ``alpha`` fixes the temperature);
    2. both critics: :func:`rlverify.torch.critic_loss` of each against one
       :func:`rlverify.torch.sac_critic_target` (the current actor at ``next_noise``, the target
       critics), summed, one step of their shared Adam;
    3. the actor: :func:`rlverify.torch.sac_actor_loss` at ``noise`` on the critics just stepped,
       one step of its Adam;

    then both target critics move by :func:`rlverify.torch.soft_update`. Every use of ``α`` in the
    step is the value before this step's temperature update. Gradients are clipped by
    :func:`~rlverify.torch.clip_grad_norm` when ``max_grad_norm`` is set. The actor acts in
    ``[-1, 1]`` per dimension; actions are scaled affinely to the env's Box bounds (the buffer
    stores the normalised ones). Acting samples the squashed Gaussian; the deterministic policy
    (``predict(deterministic=True)``, evaluation) is ``tanh`` of the mean.

    Args:
        env: a Gymnasium env with a bounded Box action space and a Box observation space, or its id.
        config: hyperparameters; ``None`` takes the preset for the env id, or the defaults.
        seed: seeds the env's first reset, its action space, NumPy and torch generators.
    """

    algo: ClassVar[str] = "sac"
    loss_names: ClassVar[tuple[str, ...]] = (
        "critic_loss",
        "actor_loss",
        "temperature_loss",
        "alpha",
    )
    config_class: ClassVar[type[SACConfig]] = SACConfig

    @staticmethod
    def default_config(env_id: str | None) -> SACConfig:
        return sac_config(env_id)

    @property
    def target_entropy(self) -> float:
        """``H̄``: the config's, or ``-dim(A)`` when it gives none."""
        given = self.config.target_entropy
        return -float(self.action_dim) if given is None else float(given)

    @property
    def learns_alpha(self) -> bool:
        """Whether the temperature is learnt (the config fixes no ``alpha``)."""
        return self.config.alpha is None

    def _build(self) -> None:
        config = self.config
        F, A = self.observation_dim, self.action_dim
        dtype = precision_dtype(config.hidden_precision)
        self.actor = GaussianActor(F, A, config.actor_hidden_sizes, hidden_dtype=dtype)
        self.critic_1 = Critic(F, A, config.critic_hidden_sizes, hidden_dtype=dtype)
        self.critic_2 = Critic(F, A, config.critic_hidden_sizes, hidden_dtype=dtype)
        self.critic_1_target = Critic(F, A, config.critic_hidden_sizes, hidden_dtype=dtype)
        self.critic_2_target = Critic(F, A, config.critic_hidden_sizes, hidden_dtype=dtype)
        rlt.hard_update(self.critic_1_target, self.critic_1)
        rlt.hard_update(self.critic_2_target, self.critic_2)
        self.critic_1_target.requires_grad_(False)
        self.critic_2_target.requires_grad_(False)
        self._actor_parameters = list(self.actor.parameters())
        self._critic_parameters = [*self.critic_1.parameters(), *self.critic_2.parameters()]
        self.actor_optimizer = torch.optim.Adam(
            self._actor_parameters, lr=config.actor_learning_rate, fused=True
        )
        self.critic_optimizer = torch.optim.Adam(
            self._critic_parameters, lr=config.critic_learning_rate, fused=True
        )
        self.temperature: Temperature | None = None
        self.alpha_optimizer: torch.optim.Adam | None = None
        if config.alpha is None:
            self.temperature = Temperature(config.initial_alpha)
            self.alpha_optimizer = torch.optim.Adam(
                self.temperature.parameters(), lr=config.alpha_learning_rate
            )
        # Tensor lists for soft_update, gathered and checked once instead of every step.
        self._target_pairs = [
            rlt.target_update.check_pairs(
                [*target.parameters(), *target.buffers()],
                [*online.parameters(), *online.buffers()],
            )
            for target, online in (
                (self.critic_1_target, self.critic_1),
                (self.critic_2_target, self.critic_2),
            )
        ]

    @property
    def alpha(self) -> float:
        """The temperature ``α`` now: the fixed one, or ``exp(log α)``."""
        if self.temperature is None:
            assert self.config.alpha is not None
            return float(self.config.alpha)
        return self.temperature.alpha()

    # -- acting

    def _noise(self, rows: int) -> torch.Tensor:
        """Standard normal ``[rows, A]`` from the agent's own torch generator."""
        return torch.randn((rows, self.action_dim), generator=self._torch_rng)

    def _sampled(self, observations: npt.NDArray[np.float32]) -> npt.NDArray[Any]:
        """Normalised actions drawn from the squashed Gaussian at ``[N, F]`` observations."""
        with torch.no_grad():
            mean, log_std = self.actor(torch.from_numpy(observations))
            action, _ = rlt.squashed_gaussian(mean, log_std, self._noise(len(observations)))
        sampled: npt.NDArray[Any] = action.numpy()
        return sampled

    def _act(self, observation: npt.NDArray[np.float32], step: int) -> tuple[Any, Any, float]:
        if step < self.config.learning_starts:
            normalised = self._np_rng.uniform(-1.0, 1.0, size=self.action_dim)
        else:
            normalised = self._sampled(observation.reshape(1, -1))[0]
        stored = np.asarray(normalised, dtype=np.float32)
        return self._to_env(stored), stored, self.alpha

    def _normalised_greedy(self, observations: npt.NDArray[np.float32]) -> npt.NDArray[Any]:
        with torch.no_grad():
            mean, _ = self.actor(torch.from_numpy(observations))
            actions: npt.NDArray[Any] = torch.tanh(mean).numpy()
            return actions

    def _exploratory(self, observations: npt.NDArray[np.float32]) -> npt.NDArray[Any]:
        return self.scale_action(self._sampled(observations)).reshape(-1, *self._env_action_shape)

    # -- learning

    def _update(self, step: int) -> tuple[float, ...]:
        config = self.config
        batch = self.buffer.sample(config.batch_size, self._np_rng)
        observations = torch.from_numpy(batch.observations)
        actions = torch.from_numpy(batch.actions)
        rewards = torch.from_numpy(batch.rewards)
        next_observations = torch.from_numpy(batch.next_observations)
        terminated = torch.from_numpy(batch.terminated)
        noise = self._noise(len(observations))
        next_noise = self._noise(len(observations))
        alpha = self.alpha  # before this step's temperature update, wherever it is used

        temperature_value = 0.0
        if self.temperature is not None and self.alpha_optimizer is not None:
            with torch.no_grad():
                mean, log_std = self.actor(observations)
                _, log_prob = rlt.squashed_gaussian(mean, log_std, noise)
            temperature_loss = rlt.sac_temperature_loss(
                self.temperature.log_alpha, log_prob, target_entropy=self.target_entropy
            )
            temperature_value = float(temperature_loss.item())
            if not math.isfinite(temperature_value):
                raise self._diverged("temperature loss", temperature_value, step)
            clear_gradients(self.alpha_optimizer)
            temperature_loss.backward()
            self.alpha_optimizer.step()

        target = rlt.sac_critic_target(
            rewards,
            next_observations,
            terminated,
            next_noise,
            actor=self.actor,
            target_critics=(self.critic_1_target, self.critic_2_target),
            gamma=config.gamma,
            alpha=alpha,
        )
        critic_value = rlt.critic_loss(self.critic_1(observations, actions), target) + (
            rlt.critic_loss(self.critic_2(observations, actions), target)
        )
        value = float(critic_value.item())
        if not math.isfinite(value):
            raise self._diverged("critic loss", value, step)
        clear_gradients(self.critic_optimizer)
        critic_value.backward()
        if config.max_grad_norm is not None:
            rlt.clip_grad_norm(gradients(self._critic_parameters), max_norm=config.max_grad_norm)
        self.critic_optimizer.step()

        policy_value = rlt.sac_actor_loss(
            observations,
            noise,
            actor=self.actor,
            critics=(self.critic_1, self.critic_2),
            alpha=alpha,
        )
        actor_value = float(policy_value.item())
        if not math.isfinite(actor_value):
            raise self._diverged("actor loss", actor_value, step)
        clear_gradients(self.actor_optimizer)
        # Into the actor's parameters only: the critics are differentiated through, not trained
        # here, so autograd skips their weight gradients.
        policy_value.backward(inputs=self._actor_parameters)
        if config.max_grad_norm is not None:
            rlt.clip_grad_norm(gradients(self._actor_parameters), max_norm=config.max_grad_norm)
        self.actor_optimizer.step()
        return value, actor_value, temperature_value, self.alpha

    def _update_targets(self) -> None:
        for target_tensors, online_tensors in self._target_pairs:
            rlt.soft_update(target_tensors, online_tensors, tau=self.config.tau)

    def _target_modules(self) -> list[torch.nn.Module]:
        return [self.critic_1_target, self.critic_2_target]

    # -- checkpoints

    def _module_parts(self) -> dict[str, Any]:
        parts: dict[str, Any] = {
            "actor": self.actor,
            "critic_1": self.critic_1,
            "critic_2": self.critic_2,
            "critic_1_target": self.critic_1_target,
            "critic_2_target": self.critic_2_target,
            "actor_optimizer": self.actor_optimizer,
            "critic_optimizer": self.critic_optimizer,
        }
        if self.temperature is not None:
            parts["temperature"] = self.temperature
            parts["alpha_optimizer"] = self.alpha_optimizer
        return parts
