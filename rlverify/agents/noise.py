"""Exploration noise for continuous actions: Gaussian and Ornstein–Uhlenbeck."""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt


class ActionNoise:
    """Base class: ``sample()`` returns one ``[A]`` float64 draw; ``reset()`` starts an episode."""

    def __init__(self, action_dim: int, sigma: float, rng: np.random.Generator) -> None:
        if isinstance(action_dim, bool) or not isinstance(action_dim, int) or action_dim < 1:
            raise ValueError(f"action_dim must be a positive integer, got {action_dim!r}")
        if not (math.isfinite(sigma) and sigma >= 0.0):
            raise ValueError(f"sigma must be finite and >= 0, got {sigma!r}")
        self.action_dim = action_dim
        self.sigma = float(sigma)
        self.rng = rng

    def sample(self) -> npt.NDArray[np.float64]:
        raise NotImplementedError

    def reset(self) -> None:
        """Forget any state carried from the previous episode."""

    def state_dict(self) -> dict[str, object]:
        return {}

    def load_state_dict(self, state: dict[str, object]) -> None:
        del state


class NoNoise(ActionNoise):
    """Zeros: the actor's action unchanged."""

    def sample(self) -> npt.NDArray[np.float64]:
        return np.zeros(self.action_dim)


class GaussianNoise(ActionNoise):
    """Independent draws ``N(0, σ²)`` per step and action dimension."""

    def sample(self) -> npt.NDArray[np.float64]:
        draw: npt.NDArray[np.float64] = self.rng.normal(0.0, self.sigma, size=self.action_dim)
        return draw


class OrnsteinUhlenbeckNoise(ActionNoise):
    r"""Temporally correlated noise, :math:`x \leftarrow x + \theta(\mu - x)\,dt + \sigma\sqrt{dt}\,
    \mathcal{N}(0, 1)` with :math:`\mu = 0`, starting from 0 each episode.

    Its stationary standard deviation is :math:`\sigma / \sqrt{2\theta}` and its correlation time
    :math:`1/(\theta\,dt)` steps, which is what lets a car rock itself up MountainCar's hill.
    """

    def __init__(
        self,
        action_dim: int,
        sigma: float,
        rng: np.random.Generator,
        *,
        theta: float = 0.15,
        dt: float = 1e-2,
    ) -> None:
        super().__init__(action_dim, sigma, rng)
        if not (math.isfinite(theta) and theta >= 0.0):
            raise ValueError(f"theta must be finite and >= 0, got {theta!r}")
        if not (math.isfinite(dt) and dt > 0.0):
            raise ValueError(f"dt must be finite and > 0, got {dt!r}")
        self.theta = float(theta)
        self.dt = float(dt)
        self.state = np.zeros(action_dim)

    def sample(self) -> npt.NDArray[np.float64]:
        step = self.rng.normal(0.0, 1.0, size=self.action_dim)
        self.state = (
            self.state - self.theta * self.state * self.dt + self.sigma * math.sqrt(self.dt) * step
        )
        current: npt.NDArray[np.float64] = self.state.copy()
        return current

    def reset(self) -> None:
        self.state = np.zeros(self.action_dim)

    def state_dict(self) -> dict[str, object]:
        return {"state": self.state.copy()}

    def load_state_dict(self, state: dict[str, object]) -> None:
        value = np.asarray(state["state"], dtype=np.float64)
        if value.shape != (self.action_dim,):
            raise ValueError(f"noise state has shape {value.shape}, expected ({self.action_dim},)")
        self.state = value.copy()
