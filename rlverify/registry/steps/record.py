"""One record per update-step algorithm: :class:`StepAlgorithm`, as
:class:`~rlverify.registry.Equation` is for an equation.

A record holds every fact the kit needs about an algorithm's step: the networks it is handed and
their target pairs, its optimiser layouts (:class:`StepForm`), its hyperparameter keywords (with
the optimisers and networks, the step's signature), its :class:`~rlverify.registry.steps.wiring.Wiring`
class and the prediction of one call of a step wired so, its bugs with their fixes, what a check of
it checks, its case strategy and the case a stored batch is judged on. The signature check, the
contract checks, the runner, the storage check, the docs and the diagnosis read the record; none of
them names an algorithm.

A record checks itself when it is made and refuses, naming the part, one that lacks a part.

This module uses NumPy only.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields
from typing import Any, Protocol

from hypothesis import strategies as st

from rlverify.registry.steps.cases import BatchArrays, Shape, StepCase
from rlverify.registry.steps.common import COMMON_BUGS, StepBug
from rlverify.registry.steps.model import CallPrediction
from rlverify.registry.steps.trajectory import CallRecord, Trajectory
from rlverify.registry.steps.wiring import Wiring

__all__ = ["PARTS", "PredictCall", "StepAlgorithm", "StepForm"]


class PredictCall(Protocol):
    """What one call of a step wired as ``wiring`` should have done: call ``index`` of ``case``,
    recorded as ``call`` (``previous``: the call before it, whose leftover ``.grad`` it may
    carry)."""

    def __call__(
        self,
        case: StepCase,
        index: int,
        call: CallRecord,
        previous: CallRecord | None,
        wiring: Any,
    ) -> CallPrediction: ...


@dataclass(frozen=True)
class StepForm:
    """One optimiser layout a step of the algorithm may declare."""

    optimizers: Mapping[str, tuple[str, ...]]
    """Each optimiser the step receives, by its keyword, and the online networks whose parameters
    it owns, in order; the checks go through them in this order."""
    declared_by: frozenset[str] = frozenset()
    """A step is given this form when its signature names one of these keywords; the first form of
    a record has none (it is the one a step gets otherwise)."""
    stepped: str = "each optimiser stepped once per call, and no other optimiser"
    """What the check says it checked of the optimiser steps in this form."""
    without: frozenset[str] = frozenset()
    """Networks and hyperparameters of the record that a step of this form does not take (SAC's
    fixed temperature takes no ``log_alpha``)."""
    adds: tuple[str, ...] = ()
    """Keywords a step of this form takes after the record's hyperparameters."""


PARTS = (
    "networks",
    "targets",
    "forms",
    "hyperparameters",
    "keywords",
    "wiring",
    "predict_call",
    "bugs",
    "checks",
    "draw_case",
    "stored_case",
)
"""The parts of a record, in the order :meth:`StepAlgorithm.missing` reports them."""


@dataclass(frozen=True)
class StepAlgorithm:
    """Everything the kit knows about one algorithm's update step (see the module docstring)."""

    name: str
    """What :func:`~rlverify.testing.check_update` is called with."""
    networks: tuple[str, ...]
    """The networks the step receives, by keyword, in the signature's order."""
    targets: Mapping[str, str]
    """Each online network's target network."""
    forms: tuple[StepForm, ...]
    """The optimiser layouts; the first is the default."""
    hyperparameters: tuple[str, ...]
    """The keywords after the networks and the optimisers (γ, τ, ...), in the signature's order."""
    keywords: Callable[[StepCase, int], Mapping[str, Any]]
    """The hyperparameter keywords' values for call ``index`` of a case (NumPy arrays become
    float32 tensors)."""
    wiring: type[Wiring]
    """The algorithm's wiring class: the right wiring is ``wiring(loss=..., clip=...)``."""
    predict_call: PredictCall
    """The reference's prediction of one call of a step wired so."""
    bugs: tuple[StepBug, ...]
    """The bug hypotheses of its step, in the order the diagnosis tries them."""
    checks: tuple[str, ...]
    """What a check of its step checks, beyond the optimiser steps, the gradients and the online
    parameters (one clause each)."""
    draw_case: Callable[[st.DrawFn, Shape], StepCase]
    """Draws one step case of the drawn shape (the case strategy)."""
    stored_case: Callable[[BatchArrays], StepCase]
    """The case a batch stored from a :class:`~rlverify.testing.ScriptedEnv` is judged on."""
    actors: tuple[str, ...] = ()
    """The networks that are policies (``[B, F]`` to ``[B, A]`` in [-1, 1]); the kit reports at
    which critic their gradient was taken."""
    delayed: tuple[str, ...] = ()
    """The optimisers that step only on the calls
    :func:`~rlverify.registry.steps.cases.actor_updates` names, when a case has a policy delay
    (TD3's actor)."""
    updates_targets: bool = False
    """The step moves its target networks; otherwise it must leave them alone."""
    continuous: bool = False
    """Its actions are ``[B, A]`` floats in [-1, 1] (else ``[B]`` indices)."""
    siblings: tuple[str, ...] = ()
    """The names of the records whose steps a step of this one is easily mistaken for (DQN and
    Double DQN, DDPG and TD3): when a step fails as this algorithm and a sibling's correct step
    explains it, or its signature is a sibling's, the report says which algorithm to check it as."""
    extra: Mapping[str, Any] = field(default_factory=dict, hash=False)
    """Anything else a record wants to keep beside it (unused by the kit)."""

    def __post_init__(self) -> None:
        for problem in self.missing():
            raise ValueError(f"step algorithm {self.name!r}: {problem}")

    def missing(self) -> list[str]:
        """Each part the record lacks, by name (see :data:`PARTS`)."""
        problems = []

        def lacks(part: str, detail: str) -> None:
            problems.append(
                f"part {PARTS.index(part) + 1} of {len(PARTS)}, {part}, is missing: {detail}"
            )

        if not self.name.isidentifier():
            problems.append("its name must be a Python identifier")
        if not self.networks:
            lacks("networks", "the step receives no networks")
        owned = {
            n for form in self.forms for networks in form.optimizers.values() for n in networks
        }
        stray = [
            n for n in (*owned, *self.targets, *self.targets.values()) if n not in self.networks
        ]
        if stray:
            lacks("networks", f"{', '.join(dict.fromkeys(stray))} are not among the networks")
        if not self.targets:
            lacks("targets", "no online network has a target network")
        if not self.forms or not all(form.optimizers for form in self.forms):
            lacks("forms", "there is no optimiser layout (each form needs its optimisers)")
        elif self.forms[0].declared_by or not all(f.declared_by for f in self.forms[1:]):
            lacks("forms", "the first form is the default (declared by nothing), the others not")
        if "gamma" not in self.hyperparameters:
            lacks("hyperparameters", "a step takes at least gamma")
        for part in ("keywords", "predict_call", "draw_case", "stored_case"):
            if not callable(getattr(self, part)):
                lacks(part, f"{part} must be a function")
        wiring: object = self.wiring  # a record made by hand may hold anything here
        typed = isinstance(wiring, type) and issubclass(wiring, Wiring)
        if not typed:
            lacks("wiring", "wiring must be a subclass of rlverify.registry.steps.wiring.Wiring")
        if not self.bugs:
            lacks("bugs", "the record names no bugs for the diagnosis")
        elif typed:
            known = {f.name for f in fields(self.wiring)}
            for bug in self.bugs:
                unknown = sorted(set(bug.changes) - known)
                if unknown:
                    lacks("bugs", f"{bug.bug} changes {', '.join(unknown)}, not in its wiring")
        if not self.checks or not all(c.strip() for c in self.checks):
            lacks("checks", "the record does not say what a check of its step checks")
        return problems

    @property
    def default_form(self) -> StepForm:
        return self.forms[0]

    def signature(self, form: int = 0) -> tuple[str, ...]:
        """The keywords a step of ``form`` takes after the batch: the networks, the optimisers
        (alphabetically) and the hyperparameters."""
        chosen = self.forms[form]
        return (
            *(n for n in self.networks if n not in chosen.without),
            *sorted(chosen.optimizers),
            *(h for h in self.hyperparameters if h not in chosen.without),
            *chosen.adds,
        )

    def form_of(self, parameters: frozenset[str] | None) -> int:
        """The form a step whose signature names ``parameters`` declares (``None``: the signature
        cannot be read, or takes ``**kwargs`` only): the first that one of them declares, else
        the default."""
        if parameters:
            for index, form in enumerate(self.forms[1:], start=1):
                if form.declared_by & parameters:
                    return index
        return 0

    def owned(self, form: int = 0) -> tuple[str, ...]:
        """Every online network, in the order of the form's optimisers."""
        return tuple(n for networks in self.forms[form].optimizers.values() for n in networks)

    def bugs_for(self, base: Wiring) -> list[StepBug]:
        """The bug hypotheses that differ from the ``base`` wiring."""
        return [bug for bug in self.bugs if bug.wiring(base) != base]

    def predict(
        self, case: StepCase, trajectory: Trajectory, wiring: Wiring
    ) -> list[CallPrediction]:
        """What a step wired as ``wiring`` does on each recorded call of ``trajectory``."""
        predictions = []
        previous: CallRecord | None = None
        for index, call in enumerate(trajectory.calls[: len(case.batches)]):
            predictions.append(self.predict_call(case, index, call, previous, wiring))
            previous = call
        return predictions

    def what_is_checked(self, wiring: Wiring, form: int = 0) -> tuple[str, ...]:
        """The clauses of the report's "Checked:" line."""
        loss = "Huber (δ = 1)" if wiring.loss == "huber" else "mean squared"
        return (
            self.forms[form].stepped,
            f"the gradient each optimiser applied: the reference {loss} loss's gradient"
            + (f", clipped to norm {wiring.clip:g}" if wiring.clip is not None else ""),
            "online parameters changed by their optimiser only",
            *(
                self.checks
                if wiring.target_update is None
                else (f"the target network {wiring.target_update.describe()}",)
            ),
            "no gradient carried over into the second call",
            "the batch and the optimisers' settings left alone",
            "time-limit truncations bootstrap, terminations (also at the time limit) do not",
        )


def with_common(*own: StepBug) -> tuple[StepBug, ...]:
    """An algorithm's own bugs, then :data:`~rlverify.registry.steps.common.COMMON_BUGS`."""
    return (*own, *COMMON_BUGS)
