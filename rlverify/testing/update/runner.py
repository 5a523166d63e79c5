"""Run a user's update step on a step case and record what it did.

The kit builds the networks of the case as ordinary :class:`torch.nn.Module`\\ s (distinct online
and target weights), one optimiser per online network, and a :class:`Batch` per call in the layout
the user asked for. While the step runs, a global optimiser step hook
(:func:`torch.optim.optimizer.register_optimizer_step_pre_hook`, public torch API) records each
``step()``: which optimiser, the ``.grad`` of every parameter it owns, and all networks'
parameters just before and just after. Nothing else about the step is assumed: it may use any
optimiser, compute its loss any way, and call ``zero_grad`` where it likes.
"""

from __future__ import annotations

import copy
import warnings
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray
from torch import Tensor, nn
from torch.optim.optimizer import (
    register_optimizer_step_post_hook,
    register_optimizer_step_pre_hook,
)

from rlverify.registry.steps.cases import Arrays, StepCase
from rlverify.registry.steps.record import StepAlgorithm
from rlverify.registry.steps.trajectory import CallRecord, StepEvent, Trajectory
from rlverify.registry.torch_networks import (
    ScalarParameter,
    torch_actor,
    torch_critic,
    torch_gaussian_actor,
    torch_mlp,
)
from rlverify.testing.conventions import Conventions
from rlverify.testing.update.context import CONTEXT, declares_context, step_context

__all__ = [
    "FOREIGN",
    "OptimizerFactory",
    "Run",
    "SteppedElsewhere",
    "build_networks",
    "default_optimizer",
    "run_step",
]

OptimizerFactory = Callable[[Iterable[nn.Parameter]], torch.optim.Optimizer]
"""Builds an optimiser over the parameters of one online network."""

FOREIGN = "another optimiser"


def default_optimizer(parameters: Iterable[nn.Parameter]) -> torch.optim.Optimizer:
    """Plain SGD with lr = 0.1: large enough that a second call starts from visibly moved weights."""
    return torch.optim.SGD(parameters, lr=0.1)


@dataclass
class Run:
    """One run of a step on a case: what it did, and what it broke on the way."""

    trajectory: Trajectory
    crash: BaseException | None = None
    crash_call: int = 0
    warned: list[str] = field(default_factory=list)
    modified_batch: list[tuple[int, str, int]] = field(default_factory=list)
    """(call, field, during) of every batch tensor the step changed: the batch of ``call``, found
    changed after call ``during`` (a later call may write into an earlier call's batch)."""
    settings_changed: list[tuple[int, str, str]] = field(default_factory=list)
    """(call, optimiser, setting) of every optimiser setting (lr, momentum, ...) the step changed,
    at its ``step()`` or after the call (a setting changed for the step and restored after it is
    seen at the step)."""
    altered_steps: list[tuple[int, str, float]] = field(default_factory=list)
    """(call, optimiser, largest difference) of every ``step()`` that moved the parameters
    otherwise than the same optimiser, with the settings it had when the call began, makes of the
    gradients it was called with (a step hook that scales the gradients or writes the weights, a
    replaced ``step``)."""


class SteppedElsewhere(ABC):
    """A step that runs somewhere else (``rlverify check --update`` runs the user's step in a
    child process): :func:`run_step` hands it the case and takes the :class:`Run` it gives back."""

    @abstractmethod
    def run_case(
        self,
        record: StepAlgorithm,
        case: StepCase,
        *,
        optimizer: OptimizerFactory,
        conventions: Conventions,
        batches: Sequence[Any] | None,
    ) -> Run: ...

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        del args, kwargs
        raise TypeError("a step that runs elsewhere is run by run_step only")


def _numpy(tensor: Tensor) -> NDArray[np.float64]:
    array: NDArray[np.float64] = tensor.detach().cpu().to(torch.float64).numpy().copy()
    return array


def _parameters(module: nn.Module) -> Arrays:
    return [_numpy(p) for p in module.parameters()]


def _gradients(parameters: Iterable[Tensor]) -> tuple[Arrays, tuple[int, ...]]:
    grads, missing = [], []
    for index, p in enumerate(parameters):
        if p.grad is None:
            grads.append(np.zeros(tuple(p.shape)))
            missing.append(index)
        else:
            grads.append(_numpy(p.grad))
    return grads, tuple(missing)


def build_networks(
    record: StepAlgorithm, case: StepCase, dtype: torch.dtype = torch.float32
) -> dict[str, nn.Module]:
    """The case's networks as torch modules: critics, the record's actors, Q-networks; a bare
    0-d parameter of the case (``case.scalars``) as a module holding it. The networks the case's
    form does not take are left out."""
    modules: dict[str, nn.Module] = {}
    for name in record.networks:
        if name in record.forms[case.form].without:
            continue
        if name in case.scalars:
            modules[name] = ScalarParameter(case.scalars[name], dtype)
            continue
        params = case.networks[name]
        if params.is_gaussian_actor:
            modules[name] = torch_gaussian_actor(params, dtype)
        elif params.is_critic:
            modules[name] = torch_critic(params, dtype)
        elif name in record.actors:
            modules[name] = torch_actor(params, dtype)
        else:
            modules[name] = torch_mlp(params, dtype)
    return modules


def _settings(optimizer: torch.optim.Optimizer) -> list[dict[str, Any]]:
    return [
        {key: value for key, value in group.items() if key != "params"}
        for group in optimizer.param_groups
    ]


def run_step(
    record: StepAlgorithm,
    case: StepCase,
    step: Callable[..., Any],
    *,
    optimizer: OptimizerFactory = default_optimizer,
    conventions: Conventions | None = None,
    batches: Sequence[Any] | None = None,
) -> Run:
    """Build the case's networks and optimisers, call ``step`` once per batch of the case, and
    record every call (see the module docstring). ``batches`` replaces the batches the step is
    given (one per call, as the user stored them); the case's stay the truth they are judged by."""
    conventions = conventions or Conventions()
    if isinstance(step, SteppedElsewhere):
        return step.run_case(
            record, case, optimizer=optimizer, conventions=conventions, batches=batches
        )
    modules = build_networks(record, case)
    owned = {
        name: [p for network in networks for p in modules[network].parameters()]
        for name, networks in record.forms[case.form].optimizers.items()
    }
    optimizers = {name: optimizer(parameters) for name, parameters in owned.items()}
    names = {id(opt): name for name, opt in optimizers.items()}
    run = Run(Trajectory())
    current: list[CallRecord] = []

    def snapshot() -> dict[str, Arrays]:
        return {name: _parameters(module) for name, module in modules.items()}

    given: list[tuple[dict[str, Tensor], Any]] = []
    """Each call's batch as given, and the batch object, to find later writes into it."""
    settings_at_start: dict[str, list[dict[str, Any]]] = {}

    def changed_settings(index: int, name: str, opt: torch.optim.Optimizer) -> None:
        after = _settings(opt)
        for group_before, group_after in zip(settings_at_start[name], after, strict=False):
            for key, value in group_before.items():
                seen = (index, name, key)
                if not _same(value, group_after.get(key)) and seen not in run.settings_changed:
                    run.settings_changed.append(seen)

    replaying = [False]
    shadows: list[tuple[torch.optim.Optimizer, list[Tensor]] | None] = []

    def pre_hook(opt: torch.optim.Optimizer, args: Any, kwargs: Any) -> None:
        if replaying[0]:
            return
        name = names.get(id(opt), FOREIGN)
        parameters = (
            owned[name] if name != FOREIGN else [p for g in opt.param_groups for p in g["params"]]
        )
        gradient, missing = _gradients(parameters)
        current[-1].events.append(StepEvent(name, gradient, missing, snapshot()))
        if name != FOREIGN:
            changed_settings(len(current) - 1, name, opt)
        # args hold the optimiser itself; a closure (which re-evaluates the loss) is not replayed
        plain = name != FOREIGN and len(args) <= 1 and not kwargs
        shadows.append(_shadow(opt, settings_at_start[name]) if plain else None)

    def post_hook(opt: torch.optim.Optimizer, _args: Any, _kwargs: Any) -> None:
        if replaying[0]:
            return
        current[-1].events[-1].after = snapshot()
        shadow = shadows.pop() if shadows else None
        if shadow is None:
            return
        replaying[0] = True
        try:
            difference = _replayed_difference(opt, *shadow)
        finally:
            replaying[0] = False
        index, name = len(current) - 1, names[id(opt)]
        if difference is not None and all(
            at != index or n != name for at, n, _ in run.altered_steps
        ):
            run.altered_steps.append((index, name, difference))

    networks: dict[str, Any] = {
        name: module.value if isinstance(module, ScalarParameter) else module
        for name, module in modules.items()
    } | optimizers
    accepted = set(record.signature(case.form))
    told = declares_context(step)
    for index, arrays in enumerate(case.batches):
        keywords = networks | {
            key: torch.tensor(value, dtype=torch.float32)
            if isinstance(value, np.ndarray)
            else value
            for key, value in record.keywords(case, index).items()
            if key in accepted
        }
        if told:  # only a step that asks for it: every other step is called as it always was
            keywords[CONTEXT] = step_context(record, case, index)
        batch = conventions.batch(arrays) if batches is None else batches[index]
        given.append(
            ({f: torch.as_tensor(getattr(batch, f)).clone() for f in _BATCH_FIELDS}, batch)
        )
        settings_at_start.clear()
        settings_at_start.update({name: _settings(opt) for name, opt in optimizers.items()})
        call = CallRecord(start=snapshot())
        current.append(call)
        pre = register_optimizer_step_pre_hook(pre_hook)
        post = register_optimizer_step_post_hook(post_hook)
        try:
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                step(batch, **keywords)
        except Exception as error:
            run.crash, run.crash_call = error, index
        finally:
            pre.remove()
            post.remove()
        run.warned += [f"{w.category.__name__}: {w.message}" for w in caught]
        call.end = snapshot()
        for network in record.owned(case.form):
            call.leftover[network] = _gradients(modules[network].parameters())[0]
        call.target_grads = tuple(
            target
            for target in (
                record.targets[n] for n in record.owned(case.form) if n in record.targets
            )
            if any(p.grad is not None for p in modules[target].parameters())
        )
        run.trajectory.calls.append(call)
        reported = {(at, name) for at, name, _ in run.modified_batch}
        for at, (fields, each) in enumerate(given):  # this call's batch, and every one before
            for name in _BATCH_FIELDS:
                now = torch.as_tensor(getattr(each, name))
                then = fields[name]
                if (at, name) not in reported and (
                    now.shape != then.shape or not torch.equal(now, then)
                ):
                    run.modified_batch.append((at, name, index))
        for name, opt in optimizers.items():
            changed_settings(index, name, opt)
        if run.crash is not None:
            break
    return run


def _shadow(
    opt: torch.optim.Optimizer, settings: list[dict[str, Any]]
) -> tuple[torch.optim.Optimizer, list[Tensor]] | None:
    """A copy of ``opt`` over copies of its parameters, with their gradients, its state and the
    ``settings`` the call began with: what ``step()`` should do, done apart. ``None`` for an
    optimiser that cannot be rebuilt from its ``defaults`` (then the step is not replayed)."""
    params = [p for group in opt.param_groups for p in group["params"]]
    copies = [p.detach().clone() for p in params]
    groups, start = [], 0
    for group, declared in zip(opt.param_groups, settings, strict=False):
        count = len(group["params"])
        groups.append({**declared, "params": copies[start : start + count]})
        start += count
    try:
        shadow = type(opt)(groups, **opt.defaults)
        state = copy.deepcopy(opt.state_dict())
        state["param_groups"] = [
            {**declared, "params": saved["params"]}
            for saved, declared in zip(state["param_groups"], settings, strict=False)
        ]
        shadow.load_state_dict(state)
    except Exception:  # a custom optimiser: its step is judged by its gradients alone
        return None
    for original, twin in zip(params, copies, strict=True):
        twin.grad = None if original.grad is None else original.grad.detach().clone()
    return shadow, copies


def _replayed_difference(
    opt: torch.optim.Optimizer, shadow: torch.optim.Optimizer, copies: list[Tensor]
) -> float | None:
    """The largest difference between what ``opt.step()`` left and what its ``shadow`` makes of
    the same gradients, where it is more than rounding; ``None`` where they agree (or the shadow
    cannot step)."""
    try:
        with torch.no_grad():
            shadow.step()
    except Exception:
        return None
    params = [p for group in opt.param_groups for p in group["params"]]
    worst = 0.0
    for actual, expected in zip(params, copies, strict=True):
        a, e = _numpy(actual), _numpy(expected)
        if a.shape != e.shape:
            return float(np.finfo(np.float64).max)
        gap = np.abs(a - e)
        if bool((gap > 1e-6 + 1e-5 * np.abs(e)).any()):
            worst = max(worst, float(gap.max()))
    return worst if worst > 0 else None


def _same(a: object, b: object) -> bool:
    if isinstance(a, Tensor) or isinstance(b, Tensor):
        return isinstance(a, Tensor) and isinstance(b, Tensor) and bool(torch.equal(a, b))
    return a == b


_BATCH_FIELDS = (
    "observations",
    "actions",
    "rewards",
    "next_observations",
    "terminated",
    "truncated",
)
