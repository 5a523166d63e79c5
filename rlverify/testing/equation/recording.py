"""What the kit keeps of a run's arguments: a NumPy critic that records its calls, and a copy of
every number an argument holds, to tell afterwards whether the call changed it."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from rlverify.reference.networks import GaussianActor, MLPActor, MLPCritic

__all__ = ["RecordingNumpyCritic", "changed", "is_tensor", "state_of"]


class RecordingNumpyCritic:
    """The NumPy side of :class:`rlverify.registry.torch_networks.RecordingCritic`."""

    def __init__(self, critic: MLPCritic, *, column: bool) -> None:
        self.critic = critic
        self.column = column
        self.calls: list[tuple[Any, Any]] = []

    def __call__(self, states: Any, actions: Any) -> NDArray[np.float64]:
        self.calls.append((_as_float(states), _as_float(actions)))
        values = self.critic(states, actions)
        return values[:, None] if self.column else values

    def action_gradient(self, state: Any, action: Any) -> NDArray[np.float64]:
        return self.critic.action_gradient(state, action)


def _as_float(value: Any) -> NDArray[np.float64] | None:
    try:
        return np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        return None


def is_tensor(value: Any) -> bool:
    return type(value).__module__.startswith("torch") and hasattr(value, "detach")


def state_of(value: Any) -> list[NDArray[np.float64]]:
    """Every number an argument holds, copied, to tell later whether it changed."""
    if is_tensor(value):
        return [value.detach().cpu().double().numpy().copy()]
    if hasattr(value, "state_dict") and callable(value.state_dict):  # a torch module
        return [t.detach().cpu().double().numpy().copy() for t in value.state_dict().values()]
    if isinstance(value, RecordingNumpyCritic):
        value = value.critic
    if isinstance(value, (MLPActor, MLPCritic, GaussianActor)):
        return [np.array(p, dtype=np.float64) for p in value.network.parameters()]
    if isinstance(value, np.ndarray):
        return [np.array(value, dtype=np.float64)]
    if isinstance(value, (list, tuple)):
        return [array for item in value for array in state_of(item)]
    return []


def changed(before: list[NDArray[np.float64]], after: list[NDArray[np.float64]]) -> bool:
    if len(before) != len(after):
        return True
    return any(
        b.shape != a.shape or not np.array_equal(b, a, equal_nan=True)
        for b, a in zip(before, after, strict=True)
    )
