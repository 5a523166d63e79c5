"""What a step is judged against: the record's prediction for a wiring, and what the check has
absorbed into it.

An :class:`Expectation` is a wiring (:mod:`rlverify.registry.steps.wiring`) plus what the record's
prediction does not express: a gradient clamp and a critic loss's factor the user declared
(``Conventions(clip_grad_value=, critic_loss_scale=)``), and, once the diagnosis has named a bug,
that bug taken into the model so that the check can look for what else differs (a gradient scaled or clamped, a delayed optimiser counting its calls from
0). A wiring bug is absorbed as its wiring; the rest lives here.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from rlverify.registry.steps.cases import StepCase
from rlverify.registry.steps.hypotheses import GradientScale
from rlverify.registry.steps.model import Alternative, CallPrediction
from rlverify.registry.steps.record import StepAlgorithm
from rlverify.registry.steps.trajectory import CallRecord, Trajectory
from rlverify.registry.steps.wiring import Wiring

__all__ = ["Expectation", "GradientChange", "actor_due", "is_critic_optimizer", "predict"]


@dataclass(frozen=True)
class GradientChange:
    """The gradient one optimiser applies, scaled by a :class:`GradientScale` (or by a declared
    ``factor``) or clamped element-wise to ``[−clamp, clamp]`` (after any norm clipping of the
    wiring)."""

    optimizer: str
    scale: GradientScale | None = None
    clamp: float | None = None
    factor: float = 1.0

    def apply(self, case: StepCase, alternative: Alternative) -> Alternative:
        factor = self.factor * (1.0 if self.scale is None else self.scale.factor(case.batch_size))
        expected = [factor * e for e in alternative.expected]
        if self.clamp is not None:
            expected = [np.clip(e, -self.clamp, self.clamp) for e in expected]
        # Clamping moves no value further from another: the bound of the scaled gradient holds.
        bound = [abs(factor) * b for b in alternative.bound]
        return Alternative(alternative.label, expected, bound)


@dataclass(frozen=True)
class Expectation:
    """The reference a run is judged by (see the module docstring)."""

    wiring: Wiring
    changes: tuple[GradientChange, ...] = ()
    """Changes to single optimisers' gradients, applied in order."""
    clamp: float | None = None
    """Every optimiser's gradient clamped element-wise to ``[−clamp, clamp]`` (declared)."""
    critic_scale: float = 1.0
    """Every critic optimiser's gradient (``critic_optimizer``, ``critic_1_optimizer``, ...) this
    multiple of the reference's (declared: ``Conventions(critic_loss_scale=)``)."""
    counted_from: int = 1
    """What a delayed optimiser's counter reads on the first call: 1 (the contract's
    ``n_updates``), or 0 (a counter incremented after its check)."""
    slack: float = 1.0
    """Comparisons are made at this many times the rounding tolerance: 1 for the right step; a
    model with a bug absorbed is a buggy formula, which rounds differently from the step."""

    def with_wiring(self, wiring: Wiring) -> Expectation:
        return replace(self, wiring=wiring)

    def with_change(self, change: GradientChange) -> Expectation:
        return replace(self, changes=(*self.changes, change))


def is_critic_optimizer(name: str) -> bool:
    """Whether the optimiser ``name`` trains critics (``critic_optimizer``, ``critic_1_optimizer``,
    ...)."""
    return name.startswith("critic")


def actor_due(case: StepCase, index: int, counted_from: int = 1) -> bool:
    """Whether call ``index`` (from 0) of a step whose counter starts at ``counted_from`` steps its
    delayed optimisers: every call without a policy delay, else when the counter is a multiple of
    it."""
    if case.policy_delay is None:
        return True
    return (index + counted_from) % case.policy_delay == 0


def _scheduled(case: StepCase, index: int, due: bool) -> StepCase:
    """``case`` with a policy delay under which call ``index`` is (or is not) a delayed call, as
    the records read it (``actor_updates``: ``(index + 1) % policy_delay == 0``)."""
    return replace(case, policy_delay=1 if due else index + 2)


def predict(
    record: StepAlgorithm, case: StepCase, trajectory: Trajectory, expectation: Expectation
) -> list[CallPrediction]:
    """What a step judged by ``expectation`` does on each recorded call of ``trajectory``."""
    if expectation.counted_from == 1 or case.policy_delay is None:
        predictions = record.predict(case, trajectory, expectation.wiring)
    else:
        predictions = []
        previous: CallRecord | None = None
        for index, call in enumerate(trajectory.calls[: len(case.batches)]):
            due = actor_due(case, index, expectation.counted_from)
            predictions.append(
                record.predict_call(
                    _scheduled(case, index, due), index, call, previous, expectation.wiring
                )
            )
            previous = call
    optimizers = record.forms[case.form].optimizers
    changes = [
        GradientChange(name, factor=expectation.critic_scale)
        for name in optimizers
        if expectation.critic_scale != 1.0 and is_critic_optimizer(name)
    ]
    changes += expectation.changes
    if expectation.clamp is not None:
        changes += [GradientChange(name, clamp=expectation.clamp) for name in optimizers]
    if not changes:
        return predictions
    for prediction in predictions:
        for change in changes:
            if change.optimizer in prediction.gradients:
                prediction.gradients[change.optimizer] = [
                    change.apply(case, alt) for alt in prediction.gradients[change.optimizer]
                ]
    return predictions
