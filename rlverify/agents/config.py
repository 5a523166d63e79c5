"""Typed hyperparameters of the agents, one docstring per field.

Every field is checked when the dataclass is built, so a bad value fails at once with a
:class:`~rlverify.errors.ConfigError` naming the field and the value, not thousands of steps later.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass
from typing import Any, Literal, TypeAlias, TypeVar

from rlverify.agents.buffer import (
    check_fits_in_memory,
    check_network_fits_in_memory,
    transition_bytes,
)
from rlverify.errors import ConfigError

_C = TypeVar("_C", "DQNConfig", "DDPGConfig", "SACConfig")
_PRECISIONS = ("float32", "bfloat16")


def _integer(owner: str, name: str, value: object, minimum: int) -> None:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise ConfigError(f"{owner}.{name} must be an integer, got {value!r}")
    if value < minimum:
        raise ConfigError(f"{owner}.{name} must be >= {minimum}, got {value!r}")


def _real(
    owner: str,
    name: str,
    value: object,
    *,
    low: float | None = None,
    high: float | None = None,
    low_open: bool = False,
) -> None:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ConfigError(f"{owner}.{name} must be a real number, got {value!r}")
    number = float(value)
    if not math.isfinite(number):
        raise ConfigError(f"{owner}.{name} must be finite, got {value!r}")
    if low is not None and (number < low or (low_open and number == low)):
        bound = ">" if low_open else ">="
        raise ConfigError(f"{owner}.{name} must be {bound} {low}, got {value!r}")
    if high is not None and number > high:
        raise ConfigError(f"{owner}.{name} must be <= {high}, got {value!r}")


def _hidden(owner: str, name: str, value: object) -> None:
    if not isinstance(value, tuple) or not value:
        raise ConfigError(
            f"{owner}.{name} must be a non-empty tuple of layer widths, got {value!r}"
        )
    for width in value:
        if isinstance(width, bool) or not isinstance(width, int) or width < 1:
            raise ConfigError(f"{owner}.{name} must hold positive integers, got {value!r}")
    check_network_fits_in_memory(value, f"{owner}.{name}={value!r}")


def _choice(owner: str, name: str, value: object, choices: tuple[str, ...]) -> None:
    if value not in choices:
        raise ConfigError(f"{owner}.{name} must be one of {', '.join(choices)}; got {value!r}")


def _optional_positive(owner: str, name: str, value: object) -> None:
    if value is not None:
        _real(owner, name, value, low=0.0, low_open=True)


def _check_replay(owner: str, config: DQNConfig | DDPGConfig | SACConfig) -> None:
    """What fails only once training runs, refused when the config is built instead: a buffer no
    machine of this size can hold, or a first gradient step with fewer transitions than a batch."""
    if config.batch_size > config.buffer_size:
        raise ConfigError(
            f"{owner}.batch_size ({config.batch_size}) must not exceed "
            f"buffer_size ({config.buffer_size})"
        )
    # The smallest transition (one observation feature, one action dimension) decides here; the
    # agent checks again with its env's sizes.
    smallest = min(transition_bytes(1, ()), transition_bytes(1, (1,)))
    check_fits_in_memory(config.buffer_size, smallest, f"{owner}.buffer_size={config.buffer_size}")
    if config.gradient_steps and config.learning_starts + 1 < config.batch_size:
        raise ConfigError(
            f"{owner}.learning_starts ({config.learning_starts}) must be at least batch_size - 1 "
            f"({config.batch_size - 1}): the first gradient step, after step learning_starts + 1, "
            f"samples a batch of {config.batch_size} from the transitions stored so far"
        )


@dataclass(frozen=True, kw_only=True)
class OffPolicyConfig:
    """The hyperparameters DQN, DDPG and SAC share: the run, the replay, the rhythm of the updates and
    keep-best; step counts are environment steps. Each agent's config adds its own."""

    total_timesteps: int = 100_000
    """Length of a training run when none is given (``rlverify train`` without ``--steps``)."""

    buffer_size: int = 100_000
    """Capacity of the replay buffer in transitions; the oldest are overwritten."""

    batch_size: int = 64
    """Transitions per gradient step."""

    gamma: float = 0.99
    """Discount factor ``γ``."""

    learning_starts: int = 1_000
    """Steps of uniformly random actions (the warm-up) before the first gradient step."""

    train_freq: int = 1
    """Environment steps between two rounds of gradient steps."""

    gradient_steps: int = 1
    """Gradient steps per round."""

    keep_best_every: int | None = None
    """If set, the greedy policy is scored every that many steps and at the run's last step, by the
    mean return of :attr:`keep_best_episodes` deterministic episodes from reset seeds 20000, 20001,
    ... (never the evaluation's 10000-10019), and the run ends with the networks of the best-scoring
    point (the later one on a tie); the optimisers keep their state. The scoring counts as training
    time and draws none of the run's randomness. ``None`` ends with the last networks."""

    keep_best_episodes: int = 10
    """Deterministic episodes per keep-best score (:attr:`keep_best_every`)."""

    hidden_precision: Literal["float32", "bfloat16"] = "float32"
    """``"bfloat16"`` runs the products between two hidden layers in bfloat16 (as ``torch.autocast``
    would): a few times faster on CPUs with AMX or AVX-512 BF16 units, slower on CPUs without. The
    input and output layers, the parameters, the optimiser state, targets and losses stay float32. It
    pays for wide networks only (measured on 400×300, not on the 64- or 128-wide presets: DQN's usual
    networks are too narrow to gain from it) and leaves a single-hidden-layer network unchanged."""

    def _check_counts(self, owner: str) -> None:
        """The shared step counts, each an integer at or above its minimum."""
        for name, minimum in (
            ("total_timesteps", 1),
            ("buffer_size", 1),
            ("batch_size", 1),
            ("learning_starts", 0),
            ("train_freq", 1),
            ("gradient_steps", 0),
            ("keep_best_episodes", 1),
        ):
            _integer(owner, name, getattr(self, name), minimum)

    def _check_keep_best_and_precision(self, owner: str) -> None:
        _choice(owner, "hidden_precision", self.hidden_precision, _PRECISIONS)
        if self.keep_best_every is not None:
            _integer(owner, "keep_best_every", self.keep_best_every, 1)


@dataclass(frozen=True, kw_only=True)
class DQNConfig(OffPolicyConfig):
    """Hyperparameters of :class:`~rlverify.agents.DQN`; step counts are environment steps.

    The fields it shares with :class:`DDPGConfig` (the run, the replay, the update rhythm,
    keep-best) are those of ``OffPolicyConfig``."""

    learning_rate: float = 1e-3
    """Adam's learning rate at the start of the run."""

    learning_rate_end: float | None = None
    """If set, the learning rate falls linearly to this over the run; ``None`` keeps it constant."""

    target_update_interval: int = 500
    """Environment steps between two target-network updates."""

    tau: float = 1.0
    """Target update rate: 1 copies the online network (hard update), below 1 blends (soft)."""

    exploration_initial_eps: float = 1.0
    """``ε`` at the start of the schedule."""

    exploration_final_eps: float = 0.05
    """``ε`` at the end of the schedule and after it."""

    exploration_fraction: float = 0.2
    """Fraction of the run over which ``ε`` falls linearly from the initial to the final value."""

    hidden_sizes: tuple[int, ...] = (128, 128)
    """Widths of the Q-network's hidden ReLU layers."""

    double_q: bool = True
    """Double DQN target: the online network picks the next action, the target network scores it."""

    loss: Literal["mse", "huber"] = "mse"
    """``"mse"``: the handout's mean squared TD error; ``"huber"``: smooth L1 on that TD error."""

    max_grad_norm: float | None = 10.0
    """Clip the global gradient norm to this value before each step; ``None`` does not clip."""

    def __post_init__(self) -> None:
        owner = "DQNConfig"
        self._check_counts(owner)
        _integer(owner, "target_update_interval", self.target_update_interval, 1)
        _real(owner, "learning_rate", self.learning_rate, low=0.0, low_open=True)
        if self.learning_rate_end is not None:
            _real(owner, "learning_rate_end", self.learning_rate_end, low=0.0)
        for name in (
            "gamma",
            "tau",
            "exploration_initial_eps",
            "exploration_final_eps",
            "exploration_fraction",
        ):
            _real(owner, name, getattr(self, name), low=0.0, high=1.0)
        if self.tau == 0.0:
            raise ConfigError(f"{owner}.tau must be > 0 (0 never updates the target), got 0")
        _check_replay(owner, self)
        _hidden(owner, "hidden_sizes", self.hidden_sizes)
        if not isinstance(self.double_q, bool):
            raise ConfigError(f"{owner}.double_q must be a bool, got {self.double_q!r}")
        _choice(owner, "loss", self.loss, ("mse", "huber"))
        _optional_positive(owner, "max_grad_norm", self.max_grad_norm)
        self._check_keep_best_and_precision(owner)


@dataclass(frozen=True, kw_only=True)
class DDPGConfig(OffPolicyConfig):
    """Hyperparameters of :class:`~rlverify.agents.DDPG`; step counts are environment steps.

    Actions are learnt in ``[-1, 1]`` per dimension (the actor ends in ``tanh``) and scaled to the
    environment's Box bounds; the noise scales are in that normalised space. The fields it shares
    with :class:`DQNConfig` are those of ``OffPolicyConfig``.
    """

    # The shared fields whose defaults differ, documented again where Sphinx renders them.
    total_timesteps: int = 50_000
    """Length of a training run when none is given (``rlverify train`` without ``--steps``)."""

    buffer_size: int = 1_000_000
    """Capacity of the replay buffer in transitions; the oldest are overwritten."""

    batch_size: int = 256
    """Transitions per gradient step."""

    actor_learning_rate: float = 1e-3
    """Adam's learning rate for the actor."""

    critic_learning_rate: float = 1e-3
    """Adam's learning rate for the critic."""

    learning_rate_end_fraction: float | None = None
    """If set, both learning rates fall linearly over the run to this fraction of their start."""

    tau: float = 0.005
    """Soft target update rate ``τ`` of both target networks, applied after every gradient step."""

    actor_hidden_sizes: tuple[int, ...] = (64, 64)
    """Widths of the actor's hidden ReLU layers."""

    critic_hidden_sizes: tuple[int, ...] = (64, 64)
    """Widths of the critic's hidden ReLU layers; it reads the state and the action concatenated."""

    noise: Literal["gaussian", "ou", "none"] = "ou"
    """Exploration noise added to the actor's action: Gaussian, Ornstein–Uhlenbeck or none."""

    noise_sigma: float = 0.5
    """Scale ``σ`` of the noise, in normalised action units."""

    noise_sigma_end: float | None = None
    """If set, ``σ`` falls linearly over the run to this value; ``None`` keeps it constant."""

    noise_theta: float = 0.15
    """Mean-reversion rate ``θ`` of the Ornstein–Uhlenbeck process."""

    noise_dt: float = 1e-2
    """Time step ``dt`` of the Ornstein–Uhlenbeck process."""

    max_grad_norm: float | None = None
    """Clip each network's gradient norm to this value before its step; ``None`` does not clip."""

    def __post_init__(self) -> None:
        owner = "DDPGConfig"
        self._check_counts(owner)
        for name in ("actor_learning_rate", "critic_learning_rate", "noise_dt"):
            _real(owner, name, getattr(self, name), low=0.0, low_open=True)
        for name in ("gamma", "tau"):
            _real(owner, name, getattr(self, name), low=0.0, high=1.0)
        if self.tau == 0.0:
            raise ConfigError(f"{owner}.tau must be > 0 (0 never updates the targets), got 0")
        _check_replay(owner, self)
        _real(owner, "noise_sigma", self.noise_sigma, low=0.0)
        if self.noise_sigma_end is not None:
            _real(owner, "noise_sigma_end", self.noise_sigma_end, low=0.0)
        if self.learning_rate_end_fraction is not None:
            _real(owner, "learning_rate_end_fraction", self.learning_rate_end_fraction, low=0.0)
        _real(owner, "noise_theta", self.noise_theta, low=0.0)
        _hidden(owner, "actor_hidden_sizes", self.actor_hidden_sizes)
        _hidden(owner, "critic_hidden_sizes", self.critic_hidden_sizes)
        _choice(owner, "noise", self.noise, ("gaussian", "ou", "none"))
        _optional_positive(owner, "max_grad_norm", self.max_grad_norm)
        self._check_keep_best_and_precision(owner)


@dataclass(frozen=True, kw_only=True)
class SACConfig(OffPolicyConfig):
    """Hyperparameters of :class:`~rlverify.agents.SAC`; step counts are environment steps.

    Actions are learnt in ``[-1, 1]`` per dimension (the squashed Gaussian ends in ``tanh``) and
    scaled to the environment's Box bounds. The temperature ``α`` is learnt towards
    :attr:`target_entropy` unless :attr:`alpha` fixes it. The fields it shares with
    :class:`DDPGConfig` are those of ``OffPolicyConfig``.
    """

    # The shared fields whose defaults differ, documented again where Sphinx renders them.
    total_timesteps: int = 50_000
    """Length of a training run when none is given (``rlverify train`` without ``--steps``)."""

    buffer_size: int = 1_000_000
    """Capacity of the replay buffer in transitions; the oldest are overwritten."""

    batch_size: int = 256
    """Transitions per gradient step."""

    actor_learning_rate: float = 3e-4
    """Adam's learning rate for the actor."""

    critic_learning_rate: float = 3e-4
    """Adam's learning rate for the two critics (one optimiser over both)."""

    alpha_learning_rate: float = 3e-4
    """Adam's learning rate for ``log α`` (unused when :attr:`alpha` fixes the temperature)."""

    tau: float = 0.005
    """Soft update rate ``τ`` of both target critics, applied after every gradient step."""

    actor_hidden_sizes: tuple[int, ...] = (256, 256)
    """Widths of the actor's hidden ReLU layers; its last layer gives the mean and ``log σ``."""

    critic_hidden_sizes: tuple[int, ...] = (256, 256)
    """Widths of each critic's hidden ReLU layers; it reads the state and the action concatenated."""

    alpha: float | None = None
    """A fixed temperature ``α >= 0``; ``None`` learns ``log α`` on the temperature loss."""

    initial_alpha: float = 1.0
    """The learnt temperature's starting value ``α_0 > 0`` (``log α`` starts at ``log α_0``)."""

    target_entropy: float | None = None
    """The entropy ``H̄`` the learnt temperature aims the policy at; ``None`` takes ``-dim(A)``."""

    max_grad_norm: float | None = None
    """Clip each network's gradient norm to this value before its step; ``None`` does not clip."""

    def __post_init__(self) -> None:
        owner = "SACConfig"
        self._check_counts(owner)
        for name in ("actor_learning_rate", "critic_learning_rate", "alpha_learning_rate"):
            _real(owner, name, getattr(self, name), low=0.0, low_open=True)
        for name in ("gamma", "tau"):
            _real(owner, name, getattr(self, name), low=0.0, high=1.0)
        if self.tau == 0.0:
            raise ConfigError(f"{owner}.tau must be > 0 (0 never updates the targets), got 0")
        _check_replay(owner, self)
        _hidden(owner, "actor_hidden_sizes", self.actor_hidden_sizes)
        _hidden(owner, "critic_hidden_sizes", self.critic_hidden_sizes)
        if self.alpha is not None:
            _real(owner, "alpha", self.alpha, low=0.0)
        _real(owner, "initial_alpha", self.initial_alpha, low=0.0, low_open=True)
        if self.target_entropy is not None:
            _real(owner, "target_entropy", self.target_entropy)
        _optional_positive(owner, "max_grad_norm", self.max_grad_norm)
        self._check_keep_best_and_precision(owner)


AgentConfig: TypeAlias = DQNConfig | DDPGConfig | SACConfig
"""Any agent's config."""


def config_to_dict(config: AgentConfig) -> dict[str, Any]:
    """The config as plain JSON-able values (tuples become lists)."""
    out: dict[str, Any] = {}
    for field in dataclasses.fields(config):
        value = getattr(config, field.name)
        out[field.name] = list(value) if isinstance(value, tuple) else value
    return out


def config_from_dict(cls: type[_C], values: dict[str, Any]) -> _C:
    """Rebuild a config saved by :func:`config_to_dict`.

    An unknown field is an error; a missing one takes its default (what a file written before the
    field existed meant), and every value goes through the config's own checks.
    """
    names = {field.name for field in dataclasses.fields(cls)}
    unknown = sorted(set(values) - names)
    if unknown:
        raise ConfigError(f"{cls.__name__} has no field(s) {', '.join(unknown)}")
    kwargs: dict[str, Any] = {k: tuple(v) if isinstance(v, list) else v for k, v in values.items()}
    return cls(**kwargs)


def replace_config(config: _C, **overrides: Any) -> _C:
    """A copy of ``config`` with the given fields replaced; an unknown field name is an error."""
    names = {field.name for field in dataclasses.fields(config)}
    unknown = sorted(set(overrides) - names)
    if unknown:
        raise ConfigError(f"{type(config).__name__} has no field(s) {', '.join(unknown)}")
    return dataclasses.replace(config, **overrides)
