"""Checked state of the parts of an agent that torch and NumPy own: networks, optimisers and the
random generators. Each ``load`` here refuses a value that this agent's own part would not write."""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from rlverify.agents import checkpoint
from rlverify.agents._env import rng_state
from rlverify.agents.episode import set_generator_state, short_action


def check_plain_state(value: Any, fresh: Any, name: str, fields: checkpoint.FieldReader) -> None:
    """``value`` has ``fresh``'s structure: the same keys, tensors and arrays of the same dtype
    and shape (finite if floating), numbers where it has numbers."""
    if isinstance(fresh, dict):
        value = fields.mapping(value, name, keys=fresh)
        for key, item in fresh.items():
            check_plain_state(value[key], item, f"{name}.{key}", fields)
    elif isinstance(fresh, torch.Tensor):
        fields.tensor(value, name, fresh)
    elif isinstance(fresh, np.ndarray):
        fields.array(value, name, shape=fresh.shape, kind=fresh.dtype.kind, finite=True)
    elif type(fresh) in (int, float):
        fields.real(value, name)
    elif type(value) is not type(fresh) or value != fresh:
        fields.expect(name, repr(fresh), value)


def check_optimizer_state(
    value: Any, optimizer: torch.optim.Optimizer, name: str, fields: checkpoint.FieldReader
) -> None:
    """An optimiser's ``state_dict`` as this agent's own optimiser would write it: the settings it
    was built with (the learning rate any finite value >= 0, as schedules change it), and per
    parameter the state tensors of that parameter's dtype and shape, finite."""
    own = optimizer.state_dict()
    value = fields.mapping(value, name, keys=("state", "param_groups"))
    groups = fields.sequence(
        value["param_groups"], f"{name}.param_groups", len(own["param_groups"])
    )
    parameters: dict[int, torch.Tensor] = {}
    for index, (group, fresh, live) in enumerate(
        zip(groups, own["param_groups"], optimizer.param_groups, strict=True)
    ):
        where = f"{name}.param_groups.{index}"
        group = fields.mapping(group, where, keys=fresh)
        for key, setting in fresh.items():
            if key == "lr":
                fields.real(group[key], f"{where}.lr", low=0.0)
            elif key == "betas":
                found = group[key]
                if not isinstance(found, (list, tuple)) or tuple(found) != tuple(setting):
                    fields.expect(f"{where}.betas", repr(tuple(setting)), found)
            elif type(group[key]) is not type(setting) or group[key] != setting:
                fields.expect(f"{where}.{key}", repr(setting), group[key])
        parameters.update(zip(fresh["params"], live["params"], strict=True))
    state = fields.mapping(value["state"], f"{name}.state")
    amsgrad = any(group.get("amsgrad") for group in optimizer.param_groups)
    keys = ("step", "exp_avg", "exp_avg_sq", *(("max_exp_avg_sq",) if amsgrad else ()))
    for index, entry in state.items():
        if isinstance(index, bool) or index not in parameters:
            fields.fail(
                f"{name}.state", f"has state for a parameter {short_action(index)} it lacks"
            )
        where = f"{name}.state.{index}"
        entry = fields.mapping(entry, where, keys=keys)
        parameter = parameters[index].detach()
        for key in keys[1:]:
            fields.tensor(entry[key], f"{where}.{key}", parameter)
        if bool((entry["exp_avg_sq"] < 0).any()):
            fields.fail(f"{where}.exp_avg_sq", "holds negative values")
        step = entry["step"]
        if not isinstance(step, torch.Tensor) or step.shape != () or not step.is_floating_point():
            fields.expect(f"{where}.step", "a scalar float tensor", step)
        count = float(step)
        if not (math.isfinite(count) and count >= 0 and count == int(count)):
            fields.expect(f"{where}.step", "a whole number of steps", count)


class Modules:
    """An agent's networks, optimisers and other parts with a ``state_dict`` (DDPG's noise), by
    the attribute names the checkpoint's ``modules`` field uses."""

    def __init__(self, parts: dict[str, Any]) -> None:
        self.parts = parts

    def state_dict(self) -> dict[str, Any]:
        return {name: part.state_dict() for name, part in self.parts.items()}

    def networks_state(self) -> dict[str, dict[str, torch.Tensor]]:
        """The networks' part of :meth:`state_dict` (no optimiser, no noise)."""
        return {
            name: part.state_dict()
            for name, part in self.parts.items()
            if isinstance(part, torch.nn.Module)
        }

    def check_state_dict(self, value: Any, fields: checkpoint.FieldReader) -> dict[str, Any]:
        """The ``modules`` field, checked against these parts: the same keys, tensors of the same
        dtype and shape, finite; the optimisers' settings as built from the config."""
        own = self.state_dict()
        modules = fields.mapping(value, "modules", keys=own)
        for name, fresh in own.items():
            where = f"modules.{name}"
            part = self.parts[name]
            if isinstance(part, torch.optim.Optimizer):
                check_optimizer_state(modules[name], part, where, fields)
            else:
                check_plain_state(modules[name], fresh, where, fields)
        return modules

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Take over a state :meth:`check_state_dict` passed."""
        for name, part in self.parts.items():
            part.load_state_dict(state[name])


_RNG_KEYS = ("numpy", "torch", "env", "action_space")


class RandomGenerators:
    """Every random generator a run draws from: the agent's NumPy and torch generators, the env's
    own and its action space's."""

    def __init__(
        self, numpy: np.random.Generator, torch_rng: torch.Generator, env: gym.Env[Any, Any]
    ) -> None:
        self.numpy = numpy
        self.torch = torch_rng
        self.env = env

    def undo_point(self) -> tuple[Any, torch.Tensor, Any]:
        """The generators a step draws from (the env's own is put back by its replay)."""
        return (
            self.numpy.bit_generator.state,
            self.torch.get_state(),
            self.env.action_space.np_random.bit_generator.state,
        )

    def undo(self, point: tuple[Any, torch.Tensor, Any]) -> None:
        numpy, torch_state, action_space = point
        self.numpy.bit_generator.state = numpy
        self.torch.set_state(torch_state)
        self.env.action_space.np_random.bit_generator.state = action_space

    def state_dict(self) -> dict[str, Any]:
        return {
            "numpy": self.numpy.bit_generator.state,
            "torch": self.torch.get_state(),
            "env": rng_state(self.env),
            "action_space": self.env.action_space.np_random.bit_generator.state,
        }

    def check_state_dict(self, value: Any, fields: checkpoint.FieldReader) -> dict[str, Any]:
        """The ``rng`` field with its keys, and a torch state this generator can take."""
        rng = fields.mapping(value, "rng", keys=_RNG_KEYS)
        return {**rng, "torch": fields.tensor(rng["torch"], "rng.torch", self.torch.get_state())}

    def load_state_dict(self, rng: dict[str, Any], fields: checkpoint.FieldReader) -> None:
        """Take over a state :meth:`check_state_dict` passed; a NumPy state of another shape is
        refused as the generator takes it."""
        generators = (
            ("rng.numpy", self.numpy.bit_generator, rng["numpy"]),
            ("rng.env", self.env.unwrapped.np_random.bit_generator, rng["env"]),
            (
                "rng.action_space",
                self.env.action_space.np_random.bit_generator,
                rng["action_space"],
            ),
        )
        for name, generator, state in generators:
            set_generator_state(generator, state, name, fields)
        self.torch.set_state(rng["torch"])
