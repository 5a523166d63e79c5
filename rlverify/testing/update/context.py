"""What a step is told about the call it is making: the spaces, the call number, the kit's noise.

A step that declares a ``context`` keyword gets a :class:`StepContext` on every call; a step that
does not is called exactly as before. The context is what an adapter around a library needs to
build that library's objects without reading it off the kit's networks (the observation size and
the action space, for a policy's spaces), to line up a library's own update counter (the call
number), and to hand the library the kit's noise where the library draws it
(:meth:`StepNoise.install`).
"""

from __future__ import annotations

import contextlib
import inspect
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import torch
from torch import Tensor

from rlverify.registry.steps.cases import StepCase
from rlverify.registry.steps.record import StepAlgorithm

__all__ = ["CONTEXT", "NoiseName", "StepContext", "StepNoise", "declares_context", "step_context"]

CONTEXT = "context"
"""The keyword a step declares to be handed its :class:`StepContext`."""

NoiseName = Literal["noise", "next_noise", "temperature_noise"]
"""The kit's noises by the keyword a step of the algorithm receives them as."""


@dataclass(frozen=True, eq=False)
class StepNoise:
    """The kit's noise of one call, the same tensors the step receives as keywords.

    TD3 has one draw, the target policy smoothing noise (σ included: a library that scales a
    standard normal draw by its own ``policy_noise`` is given ``policy_noise = 1``); SAC has the
    standard normal reparameterisation noise at the batch's observations, at its next
    observations, and (for a temperature loss taken after the actor's step, CleanRL's) a fresh
    draw at the observations."""

    noise: Tensor
    """TD3: the smoothing noise ``[B, A]`` before clipping; SAC: ``ε`` at
    ``batch.observations``."""
    next_noise: Tensor | None = None
    """SAC: ``ε'`` at ``batch.next_observations``; ``None`` for TD3."""
    temperature_noise: Tensor | None = None
    """SAC: the fresh ``ε`` of a temperature loss after the actor's step; ``None`` for TD3."""

    @contextlib.contextmanager
    def install(self, *order: NoiseName) -> Iterator[None]:
        """While the block runs, the library's standard normal draws of the noise's shape are the
        kit's noises, one draw each, in ``order`` (by default ``"noise"`` alone).

        A draw is ``torch.randn(shape)``, ``torch.randn_like(tensor)`` or ``tensor.normal_()`` of
        that shape, which is how ``torch.distributions.Normal.rsample`` draws its ``ε`` (it then
        returns ``loc + ε·scale``, as with the kit's ``ε``); ``normal_(mean, std)`` writes the
        noise as it is, ignoring ``mean`` and ``std``. Draws of other shapes are torch's. A draw
        beyond those in ``order``, or fewer draws than that by the end of the block, is a
        ``RuntimeError``: the order the library draws in is not the one given. Install where the
        library draws (around its update call, not the whole step), and give the order the
        library draws in: Stable-Baselines3's ``SAC.train`` samples at the observations first
        (``"noise", "next_noise"``), Tianshou's and TorchRL's SAC the target first
        (``"next_noise", "noise"``)."""
        names = order or ("noise",)
        draws = []
        for name in names:
            value = getattr(self, name)
            if value is None:
                raise ValueError(f"this call has no {name}")
            draws.append(value)
        with _installed(draws, names):
            yield


@contextlib.contextmanager
def _installed(draws: list[Tensor], names: tuple[str, ...]) -> Iterator[None]:
    queue = list(draws)
    randn, randn_like, normal_ = torch.randn, torch.randn_like, torch.Tensor.normal_

    def take(shape: Any) -> Tensor | None:
        if not queue or tuple(shape) != tuple(queue[0].shape):
            if not queue and tuple(shape) == tuple(draws[-1].shape):
                raise RuntimeError(
                    f"a draw of shape {tuple(shape)} beyond the {len(draws)} installed "
                    f"({', '.join(names)})"
                )
            return None
        return queue.pop(0)

    def kit_randn(*args: Any, **kwargs: Any) -> Tensor:
        size = kwargs.get("size", args[0] if len(args) == 1 else args)
        if isinstance(size, (tuple, list, torch.Size)):
            draw = take(size)
            if draw is not None:
                dtype = kwargs.get("dtype") or torch.get_default_dtype()
                return draw.to(dtype).clone()
        return randn(*args, **kwargs)

    def kit_randn_like(tensor: Tensor, *args: Any, **kwargs: Any) -> Tensor:
        draw = take(tensor.shape)
        if draw is None:
            return randn_like(tensor, *args, **kwargs)
        return draw.to(tensor.dtype).clone()

    def kit_normal_(tensor: Tensor, *args: Any, **kwargs: Any) -> Tensor:
        draw = take(tensor.shape)
        if draw is None:
            out: Tensor = normal_(tensor, *args, **kwargs)
            return out
        return tensor.copy_(draw)

    # torch's own functions, patched for the block and put back after it: the draws are inside
    # the library's code, which takes no generator or noise argument.
    setattr(torch, "randn", kit_randn)  # noqa: B010
    setattr(torch, "randn_like", kit_randn_like)  # noqa: B010
    setattr(torch.Tensor, "normal_", kit_normal_)  # noqa: B010
    try:
        yield
    finally:
        setattr(torch, "randn", randn)  # noqa: B010
        setattr(torch, "randn_like", randn_like)  # noqa: B010
        setattr(torch.Tensor, "normal_", normal_)  # noqa: B010
    if queue:
        raise RuntimeError(
            f"the block drew {len(draws) - len(queue)} of {len(draws)} noises installed "
            f"({', '.join(names)})"
        )


@dataclass(frozen=True)
class StepContext:
    """What the kit tells a step that declares a ``context`` keyword, on every call.

    The spaces are those of the case: the observations are ``[B, observation_size]``; a discrete
    action space has ``action_count`` actions (DQN, Double DQN), a continuous one actions of
    ``action_shape`` in ``[action_low, action_high]`` on every dimension (DDPG, TD3, SAC)."""

    call: int
    """This call's number, from 1: the ``call N`` of the kit's reports, and TD3's and SAC's
    ``n_updates``."""
    observation_size: int
    """The number of observation features ``F``."""
    action_count: int | None
    """A discrete action space's number of actions (Gymnasium's ``Discrete(n).n``); ``None`` for
    a continuous one."""
    action_shape: tuple[int, ...] | None
    """A continuous action space's shape, ``(A,)``; ``None`` for a discrete one."""
    action_low: float | None
    """The lower bound of every continuous action dimension (``-1.0``); ``None`` if discrete."""
    action_high: float | None
    """The upper bound of every continuous action dimension (``1.0``); ``None`` if discrete."""
    noise: StepNoise | None
    """The kit's noise of this call (TD3, SAC); ``None`` for an algorithm without noise."""

    @property
    def discrete(self) -> bool:
        """Whether the action space is discrete."""
        return self.action_count is not None


def declares_context(step: Callable[..., Any]) -> bool:
    """Whether ``step`` names a ``context`` parameter (a step taking ``**kwargs`` alone does not:
    it is called as before)."""
    try:
        parameters = inspect.signature(step).parameters
    except (TypeError, ValueError):
        return False
    parameter = parameters.get(CONTEXT)
    return parameter is not None and parameter.kind not in (
        inspect.Parameter.VAR_POSITIONAL,
        inspect.Parameter.VAR_KEYWORD,
    )


def step_context(record: StepAlgorithm, case: StepCase, index: int) -> StepContext:
    """The context of call ``index`` (from 0) of ``case``: its spaces, ``call = index + 1``, and
    the noise of that call as float32 tensors."""
    arrays = case.batches[index]
    actions = np.asarray(arrays.actions)
    discrete = np.issubdtype(actions.dtype, np.integer)
    values = record.keywords(case, index)
    return StepContext(
        call=index + 1,
        observation_size=int(np.asarray(arrays.observations).shape[1]),
        action_count=_action_count(record, case) if discrete else None,
        action_shape=None if discrete else (int(actions.shape[1]),),
        action_low=None if discrete else -1.0,
        action_high=None if discrete else 1.0,
        noise=_noise(values),
    )


def _action_count(record: StepAlgorithm, case: StepCase) -> int:
    """A discrete step's number of actions: the output width of its first network (the
    Q-network)."""
    return case.networks[record.networks[0]].out_features


def _noise(values: Mapping[str, Any]) -> StepNoise | None:
    if values.get("noise") is None:
        return None

    def tensor(name: str) -> Tensor | None:
        value = values.get(name)
        return None if value is None else torch.tensor(value, dtype=torch.float32)

    noise = tensor("noise")
    assert noise is not None
    return StepNoise(noise, tensor("next_noise"), tensor("temperature_noise"))
