"""The layouts other libraries' code takes its inputs in, for :func:`~rlverify.testing.check_equation`
and :func:`~rlverify.testing.check_update` alike.

One :class:`Conventions` value says how the kit hands its inputs over: ``[B, 1]`` columns, float or
int done flags, an inverted ``done_mask = 1 − d``, modules instead of lists of tensors for a target
update; and, for a step, what it makes of its gradients by design: an element-wise clamp, a
factor in front of its critics' loss. The kit keeps its cases in its own layout and judges by the same reference either way; only
what the implementation receives (and, for ``[B, 1]`` columns, the shape it may return) changes.
Importing this module loads no torch.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, fields, replace
from itertools import product
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

if TYPE_CHECKING:
    import torch

    from rlverify.registry import Equation
    from rlverify.registry.steps.cases import BatchArrays
    from rlverify.testing._core.batch import Batch

__all__ = ["Conventions", "tensor_module"]

Flags = Literal["bool", "float", "int"]


@dataclass(frozen=True)
class Conventions:
    """The layout an implementation expects, for code written to another library's conventions.

    The default is rlverify's own layout. The kit converts its inputs to the layout asked for, and
    judges the implementation by the same reference either way.
    """

    columns: bool = False
    """Per-transition ``[B]`` values as ``[B, 1]`` columns, as Stable-Baselines3's replay buffer
    returns them: in a step's batch ``rewards``, ``terminated`` and ``truncated`` (and DQN's
    ``actions``); in :func:`~rlverify.testing.check_equation` the equation's
    :attr:`~rlverify.registry.Equation.columns` (rewards and dones of a target, actions and targets
    of a loss), and a ``[B]`` result may come back as ``[B, 1]``."""
    flags: Flags = "bool"
    """The dtype of ``terminated`` (and a batch's ``truncated``): bool, float32 (0.0 or 1.0) or
    int64."""
    done_mask: bool = False
    """``terminated`` holds the continuation mask ``1 − terminated`` (1 where the episode goes on),
    as buffers that store a ``done_mask`` do; ``truncated`` is unchanged."""
    modules: bool = False
    """A target update (``soft_update``, ``hard_update``) gets its target and online parameters as
    :class:`torch.nn.Module`\\ s (whose ``parameters()`` share the kit's tensors), as Tianshou's
    ``polyak_parameter_update(tgt, src, tau)`` takes them, instead of lists of tensors. A step's
    networks are modules always."""
    clip_grad_value: float | None = None
    """A step clamps every gradient element-wise to ``[−c, c]`` before each optimiser's step
    (``p.grad.clamp_(-c, c)`` as in PyTorch's DQN tutorial, or
    ``torch.nn.utils.clip_grad_value_(parameters, c)``): the kit clamps the reference's gradient
    the same way. The element-wise counterpart of :func:`~rlverify.testing.check_update`'s
    ``max_grad_norm`` (which scales the whole gradient to a norm); with both, the norm is clipped
    first. ``None``: no clamp; an undeclared clamp is named ``gradient_clamped_by_value``.
    :func:`~rlverify.testing.check_equation` takes no such option."""
    critic_loss_scale: float = 1.0
    """A step (DDPG, TD3, SAC) minimises this multiple of the reference's critic loss, so every
    critic optimiser applies this multiple of the reference's gradient: ``0.5`` for
    Stable-Baselines3's SAC, whose critic loss is ``0.5 · Σ_k MSE(Q_k, y)`` where the reference
    (and CleanRL) sums the critics' MSEs. The kit scales the reference's critic gradient the same
    way (before any clamp). Undeclared, a factor 2 or ½ is named ``gradient_doubled`` or
    ``gradient_halved``. :func:`~rlverify.testing.check_equation` takes no such option."""

    def __post_init__(self) -> None:
        if self.flags not in ("bool", "float", "int"):
            raise ValueError(f"flags must be 'bool', 'float' or 'int', got {self.flags!r}")
        for name in ("columns", "done_mask", "modules"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name} must be True or False, got {getattr(self, name)!r}")
        clamp = self.clip_grad_value
        if clamp is not None and (
            isinstance(clamp, bool)
            or not isinstance(clamp, (int, float))
            or not (0.0 < clamp < float("inf"))
        ):
            raise ValueError(f"clip_grad_value must be a positive number or None, got {clamp!r}")
        scale = self.critic_loss_scale
        if (
            isinstance(scale, bool)
            or not isinstance(scale, (int, float))
            or not (0.0 < scale < float("inf"))
        ):
            raise ValueError(f"critic_loss_scale must be a positive number, got {scale!r}")

    def describe(self) -> str:
        parts = []
        if self.columns:
            parts.append("[B, 1] columns")
        if self.flags != "bool":
            parts.append(f"{self.flags} flags")
        if self.done_mask:
            parts.append("terminated as a done mask (1 − d)")
        if self.modules:
            parts.append("target updates on modules")
        if self.clip_grad_value is not None:
            parts.append(f"gradients clamped element-wise to ±{self.clip_grad_value:g}")
        if self.critic_loss_scale != 1.0:
            parts.append(f"critic loss scaled by {self.critic_loss_scale:g}")
        return ", ".join(parts) or "rlverify's layout ([B] columns, bool flags)"

    def code(self) -> str:
        """This value as Python, the options that differ from the default only."""
        default = Conventions()
        options = [
            f"{f.name}={getattr(self, f.name)!r}"
            for f in fields(self)
            if getattr(self, f.name) != getattr(default, f.name)
        ]
        return f"Conventions({', '.join(options)})"

    # converting one value

    def flag(self, terminated: Any) -> Any:
        """A boolean ``terminated`` (a tensor or an array) in this layout's flag: inverted where
        :attr:`done_mask`, in :attr:`flags`' dtype (not yet a column)."""
        value = ~terminated if self.done_mask else terminated
        if _is_tensor(value):
            import torch

            kind = {"bool": torch.bool, "float": torch.float32, "int": torch.int64}[self.flags]
            return value.to(kind)
        kinds = {"bool": np.bool_, "float": np.float64, "int": np.int64}
        return np.asarray(value).astype(kinds[self.flags])

    def column(self, value: Any) -> Any:
        """A ``[B]`` value as a ``[B, 1]`` column where :attr:`columns`, else as it is."""
        if not self.columns or np.ndim(value) != 1:
            return value
        return value[:, None]

    def batch(self, arrays: BatchArrays, dtype: torch.dtype | None = None) -> Batch:
        """``arrays`` as a step's :class:`~rlverify.testing.Batch` in this layout (floats in
        ``dtype``, float32 by default)."""
        import torch

        from rlverify.testing._core.batch import Batch

        floats = torch.float32 if dtype is None else dtype

        def tensor(values: Any, kind: torch.dtype) -> torch.Tensor:
            return torch.as_tensor(np.array(values), dtype=kind)

        discrete = arrays.actions.ndim == 1
        actions = (
            self.column(tensor(arrays.actions, torch.int64))
            if discrete
            else tensor(arrays.actions, floats)
        )
        as_flags = replace(self, done_mask=False)  # truncated is never inverted
        return Batch(
            observations=tensor(arrays.observations, floats),
            actions=actions,
            rewards=self.column(tensor(arrays.rewards, floats)),
            next_observations=tensor(arrays.next_observations, floats),
            terminated=self.column(self.flag(tensor(arrays.terminated, torch.bool))),
            truncated=self.column(as_flags.flag(tensor(arrays.truncated, torch.bool))),
        )

    # an equation's arguments

    def unfit(self, equation: Equation) -> list[str]:
        """The options that do not apply to ``equation``, each with why."""
        arguments = (*equation.positional, *equation.keyword)
        problems = []
        if self.columns and not equation.columns:
            problems.append(f"columns=True: {equation.name} takes no per-transition [B] column")
        if (self.flags != "bool" or self.done_mask) and "terminated" not in arguments:
            option = "done_mask=True" if self.done_mask else f"flags={self.flags!r}"
            problems.append(f"{option}: {equation.name} takes no terminated flag")
        if self.modules and not _is_target_update(equation):
            problems.append(f"modules=True: {equation.name} is not a target update")
        if self.clip_grad_value is not None:
            problems.append(
                "clip_grad_value: a gradient clamp belongs to an update step (check_update)"
            )
        if self.critic_loss_scale != 1.0:
            problems.append(
                "critic_loss_scale: a critic loss's factor belongs to an update step (check_update)"
            )
        return problems

    def arguments(self, equation: Equation, named: dict[str, Any]) -> dict[str, Any]:
        """``named`` (the equation's arguments in rlverify's layout) in this layout: what the
        implementation receives."""
        converted = dict(named)
        if "terminated" in converted:
            converted["terminated"] = self.flag(converted["terminated"])
        for name in equation.columns:
            converted[name] = self.column(converted[name])
        if self.modules and _is_target_update(equation):
            for name in ("target", "online"):
                converted[name] = tensor_module(converted[name])
        return converted

    def result(self, equation: Equation, result: Any) -> Any:
        """An implementation's result back in rlverify's layout: a ``[B, 1]`` column of an
        equation with :attr:`~rlverify.registry.Equation.columns` as ``[B]``."""
        if self.columns and equation.columns and np.ndim(result) == 2 and np.shape(result)[1] == 1:
            return result[:, 0]
        return result

    def alternatives(self, equation: Equation, *, modules: bool = True) -> list[Conventions]:
        """The other layouts that apply to ``equation``, fewest changed options first (without
        ``modules``, none on modules: the NumPy backend's)."""
        arguments = (*equation.positional, *equation.keyword)
        flags: tuple[Flags, ...] = (
            ("bool", "float", "int") if "terminated" in arguments else ("bool",)
        )
        choices = product(
            (False, True) if equation.columns else (False,),
            flags,
            (False, True) if "terminated" in arguments else (False,),
            (False, True) if modules and _is_target_update(equation) else (False,),
        )
        found = [
            Conventions(columns=c, flags=f, done_mask=d, modules=m)
            for c, f, d, m in choices
            if Conventions(columns=c, flags=f, done_mask=d, modules=m) != self
        ]
        return sorted(found, key=self._distance)

    def _distance(self, other: Conventions) -> int:
        return sum(getattr(self, f.name) != getattr(other, f.name) for f in fields(self))


def _is_tensor(value: Any) -> bool:
    return type(value).__module__.startswith("torch") and hasattr(value, "detach")


def _is_target_update(equation: Equation) -> bool:
    return equation.in_place == "target" and "online" in equation.positional


def tensor_module(tensors: Sequence[Any]) -> torch.nn.Module:
    """A :class:`torch.nn.Module` whose ``parameters()`` are ``tensors``, in order, sharing their
    storage (writes into a parameter are writes into the tensor), with their ``requires_grad``."""
    from torch import nn

    module = nn.Module()
    module.tensors = nn.ParameterList(
        [nn.Parameter(t, requires_grad=t.requires_grad) for t in tensors]
    )
    return module
