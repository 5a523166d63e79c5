"""A preallocated NumPy ring buffer of transitions for off-policy agents."""

from __future__ import annotations

import itertools
import numbers
import os
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
import numpy.typing as npt

from rlverify.errors import CheckpointError, ConfigError

if TYPE_CHECKING:
    from rlverify.agents.checkpoint import FieldReader


class Batch(NamedTuple):
    """A mini-batch of ``B`` transitions, row ``i`` of each array being one transition."""

    observations: npt.NDArray[np.float32]
    """``[B, F]``."""
    actions: npt.NDArray[np.generic]
    """``[B]`` int64 for discrete actions, ``[B, A]`` float32 for continuous ones."""
    rewards: npt.NDArray[np.float32]
    """``[B]``."""
    next_observations: npt.NDArray[np.float32]
    """``[B, F]``: the real observation after the action, also at the end of an episode."""
    terminated: npt.NDArray[np.bool_]
    """``[B]``: the episode ended in a terminal state; the target must not bootstrap."""
    truncated: npt.NDArray[np.bool_]
    """``[B]``: the episode was cut by a time limit, not ended; the target still bootstraps."""


class UndoPoint(NamedTuple):
    """The buffer before one :meth:`ReplayBuffer.add`, for :meth:`ReplayBuffer.undo`."""

    position: int
    size: int
    row: tuple[npt.NDArray[np.generic], ...] | None


def _is_int(value: object) -> bool:
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


def physical_memory() -> int | None:
    """The machine's physical memory in bytes, or ``None`` where the OS does not say."""
    try:
        return int(os.sysconf("SC_PAGE_SIZE")) * int(os.sysconf("SC_PHYS_PAGES"))
    except (AttributeError, ValueError, OSError):
        return None


def transition_bytes(observation_dim: int, action_shape: tuple[int, ...]) -> int:
    """Bytes one stored transition takes: two float32 observations, the action (int64 index or
    float32 vector), a float32 reward and two flags."""
    action = 8 if action_shape == () else 4 * int(np.prod(action_shape))
    return 2 * 4 * observation_dim + action + 4 + 2


def _size(n: float) -> str:
    for unit in ("bytes", "KB", "MB", "GB", "TB", "PB"):
        if n < 1000 or unit == "PB":
            return f"{n:.0f} {unit}" if unit == "bytes" else f"{n:.1f} {unit}"
        n /= 1000
    raise AssertionError  # pragma: no cover


def check_fits_in_memory(capacity: int, each: int, what: str) -> None:
    """Refuse ``capacity`` transitions of ``each`` bytes that the machine's memory cannot hold:
    NumPy would fail with a MemoryError, or reserve it lazily and be killed when it fills."""
    memory = physical_memory()
    needed = capacity * each
    if memory is not None and needed > memory:
        raise ConfigError(
            f"{what} needs {_size(needed)} for its transitions ({each} bytes each); this machine "
            f"has {_size(memory)} of memory"
        )


NETWORK_COPIES = 5
"""Float32 copies of a network's parameters that training keeps: the online network, its target,
the gradient and Adam's two moments."""


def check_network_fits_in_memory(hidden_sizes: tuple[int, ...], what: str) -> None:
    """Refuse hidden layers whose weights alone the machine's memory cannot hold in training: the
    layers between the hidden widths (the input and output layers, which depend on the env, come
    on top), :data:`NETWORK_COPIES` float32 copies. torch would fail with a bare RuntimeError when
    the network is built."""
    memory = physical_memory()
    weights = sum(a * b + b for a, b in itertools.pairwise(hidden_sizes))
    needed = NETWORK_COPIES * 4 * weights
    if memory is not None and needed > memory:
        raise ConfigError(
            f"{what} needs at least {_size(needed)} for its network ({weights:,} weights between "
            f"its hidden layers, {NETWORK_COPIES} float32 copies in training: the network, its "
            f"target, the gradient and Adam's two moments); this machine has {_size(memory)} of "
            "memory"
        )


_FIELDS = ("observations", "actions", "rewards", "next_observations", "terminated", "truncated")


class ReplayBuffer:
    """Fixed-capacity ring buffer; once full, each new transition overwrites the oldest.

    All arrays are allocated up front. ``terminated`` and ``truncated`` are kept apart: only
    ``terminated`` stops bootstrapping. ``next_observation`` is the real observation the step
    returned, so a transition never spans two episodes; with a Gymnasium 1.x vector env (next-step
    autoreset), do not add the step that follows a finished episode: it is the reset, not a
    transition.

    Raises:
        ConfigError: the buffer would not fit in the machine's physical memory.

    Args:
        capacity: most transitions held.
        observation_dim: ``F``, length of a (flattened) observation.
        action_shape: ``()`` for a discrete action (stored as int64), ``(A,)`` for a continuous one
            (stored as float32).
    """

    def __init__(self, capacity: int, observation_dim: int, action_shape: tuple[int, ...]) -> None:
        for name, value in (("capacity", capacity), ("observation_dim", observation_dim)):
            if not _is_int(value) or value < 1:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
        if action_shape not in ((),) and (len(action_shape) != 1 or action_shape[0] < 1):
            raise ValueError(f"action_shape must be () or (A,) with A >= 1, got {action_shape!r}")
        self.capacity = int(capacity)
        self.observation_dim = int(observation_dim)
        self.action_shape = tuple(action_shape)
        each = transition_bytes(self.observation_dim, self.action_shape)
        check_fits_in_memory(self.capacity, each, f"a replay buffer of capacity {self.capacity}")
        action_dtype = np.int64 if self.action_shape == () else np.float32
        self.observations = np.zeros((self.capacity, self.observation_dim), np.float32)
        self.next_observations = np.zeros((self.capacity, self.observation_dim), np.float32)
        self.actions = np.zeros((self.capacity, *self.action_shape), action_dtype)
        self.rewards = np.zeros(self.capacity, np.float32)
        self.terminated = np.zeros(self.capacity, np.bool_)
        self.truncated = np.zeros(self.capacity, np.bool_)
        self._position = 0
        self._size = 0

    def __len__(self) -> int:
        """Number of transitions held, at most ``capacity``."""
        return self._size

    def add(
        self,
        observation: npt.ArrayLike,
        action: npt.ArrayLike,
        reward: float,
        next_observation: npt.ArrayLike,
        terminated: bool,
        truncated: bool,
    ) -> None:
        """Store one transition, overwriting the oldest when full.

        Args:
            observation: ``[F]``.
            action: a scalar index (discrete) or ``[A]`` (continuous).
            reward: the reward of the step.
            next_observation: ``[F]``, the observation the step returned (the final one at an
                episode's end, never the next episode's first).
            terminated: the episode reached a terminal state.
            truncated: the episode was cut by a time limit.
        """
        i = self._position
        self.observations[i] = observation
        self.actions[i] = action
        self.rewards[i] = reward
        self.next_observations[i] = next_observation
        self.terminated[i] = terminated
        self.truncated[i] = truncated
        self._position = (i + 1) % self.capacity
        if self._size < self.capacity:
            self._size += 1

    def undo_point(self) -> UndoPoint:
        """What :meth:`undo` needs to take back the next :meth:`add`: the write position, the
        size, and the row the add overwrites when the buffer is full."""
        i = self._position
        row = None
        if self._size == self.capacity:
            row = tuple(getattr(self, name)[i].copy() for name in _FIELDS)
        return UndoPoint(i, self._size, row)

    def undo(self, point: UndoPoint) -> None:
        """Put the buffer back as it was at ``point`` (from :meth:`undo_point`)."""
        if point.row is not None:
            for name, value in zip(_FIELDS, point.row, strict=True):
                getattr(self, name)[point.position] = value
        self._position = point.position
        self._size = point.size

    def sample(self, batch_size: int, rng: np.random.Generator) -> Batch:
        """``batch_size`` transitions drawn uniformly, with replacement, from the filled part.

        Raises:
            ValueError: if the buffer holds fewer than ``batch_size`` transitions.
        """
        if not _is_int(batch_size):
            raise ValueError(f"batch_size must be an integer, got {batch_size!r}")
        if batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {batch_size}")
        if self._size < batch_size:
            raise ValueError(
                f"cannot sample a batch of {batch_size} from a replay buffer holding "
                f"{self._size} transition(s); add more first"
            )
        index = rng.integers(0, self._size, size=batch_size)
        return Batch(
            self.observations[index],
            self.actions[index],
            self.rewards[index],
            self.next_observations[index],
            self.terminated[index],
            self.truncated[index],
        )

    def state_dict(self) -> dict[str, object]:
        """The filled part and the write position, as NumPy arrays and integers."""
        state: dict[str, object] = {
            name: getattr(self, name)[: self._size].copy() for name in _FIELDS
        }
        state["position"] = self._position
        state["size"] = self._size
        state["capacity"] = self.capacity
        return state

    @property
    def position(self) -> int:
        """Where the next transition goes (the oldest one once the buffer is full)."""
        return self._position

    def load_state_dict(self, state: dict[str, object]) -> None:
        """Restore what :meth:`state_dict` returned.

        Every field is checked first (the same keys, integers in range, arrays of this buffer's
        dtypes and shapes, finite floats); anything else is a CheckpointError and the buffer is
        left as it was.
        """
        if not isinstance(state, dict):
            raise CheckpointError(f"replay buffer state must be a dict, got {type(state).__name__}")
        expected = (*_FIELDS, "position", "size", "capacity")
        unexpected = sorted(str(key) for key in state if key not in expected)
        missing = [key for key in expected if key not in state]
        if missing or unexpected:
            raise CheckpointError(
                f"replay buffer state lacks {missing} or has unexpected {unexpected}"
            )
        numbers_ = {name: state[name] for name in ("size", "position", "capacity")}
        for name, value in numbers_.items():
            if not _is_int(value):
                raise CheckpointError(f"replay buffer {name} must be an integer, got {value!r}")
        size, position, capacity = (int(numbers_[n]) for n in ("size", "position", "capacity"))  # type: ignore[call-overload]
        if capacity != self.capacity or not 0 <= size <= capacity or not 0 <= position < capacity:
            raise CheckpointError(
                f"replay buffer state (capacity {capacity}, size {size}, position {position}) "
                f"does not fit a buffer of capacity {self.capacity}"
            )
        if size < capacity and position != size:
            raise CheckpointError(
                f"replay buffer position {position} is not its size {size} while it is not full"
            )
        arrays = {}
        for name in _FIELDS:
            array = state[name]
            own = getattr(self, name)
            if not isinstance(array, np.ndarray) or array.dtype != own.dtype:
                found = array.dtype if isinstance(array, np.ndarray) else type(array).__name__
                raise CheckpointError(f"replay buffer field {name} is {found}, not {own.dtype}")
            if array.shape != (size, *own.shape[1:]):
                raise CheckpointError(
                    f"replay buffer field {name} has shape {array.shape}, "
                    f"expected {(size, *own.shape[1:])}"
                )
            if array.dtype.kind == "f" and not np.isfinite(array).all():
                raise CheckpointError(
                    f"replay buffer field {name} holds values that are not finite"
                )
            arrays[name] = array
        for name, array in arrays.items():
            getattr(self, name)[:size] = array
        self._size = size
        self._position = position

    def load_checked(
        self,
        value: object,
        fields: FieldReader,
        *,
        steps: int,
        discrete_actions: int | None,
    ) -> None:
        """The checkpoint's ``buffer`` field, loaded by :meth:`load_state_dict`, then checked
        against the run: as many transitions as ``steps`` taken leave, each action what the agent
        stores (an index below ``discrete_actions``, or without it a normalised action in
        ``[-1, 1]``)."""
        try:
            self.load_state_dict(fields.mapping(value, "buffer"))
        except CheckpointError as error:
            fields.fail("buffer", f"does not fit: {error}")
        actions = self.actions[: len(self)]
        if discrete_actions is not None:
            if actions.size and (actions.min() < 0 or actions.max() >= discrete_actions):
                fields.fail("buffer.actions", f"holds indices outside [0, {discrete_actions - 1}]")
        elif not (np.isfinite(actions).all() and (np.abs(actions) <= 1.0).all()):
            fields.fail("buffer.actions", "holds actions outside [-1, 1]")
        if len(self) != min(steps, self.capacity) or (
            self.capacity and self.position != steps % self.capacity
        ):
            fields.fail(
                "buffer",
                f"holds {len(self)} transitions at position {self.position}, which does "
                f"not fit {steps} steps taken",
            )
