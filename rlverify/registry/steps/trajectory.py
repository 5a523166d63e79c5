"""What the kit observes of one run of an update step.

The kit cannot see inside a user's step; it sees what the step does to the objects it is handed. For
each call it records (:class:`CallRecord`) every network's parameters at the start and at the end,
and, for every ``optimizer.step()``, the gradient that optimiser applied (each parameter's ``.grad``
as the step ran, by a pre-step hook) and every network's parameters just before and just after.

This module uses NumPy only.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from rlverify.registry.steps.cases import Arrays

__all__ = ["CallRecord", "StepEvent", "Trajectory"]


@dataclass
class StepEvent:
    """One ``step()`` of one optimiser, inside one call of the user's step."""

    optimizer: str
    """The keyword the optimiser was passed under, or ``"another optimiser"``."""
    gradient: Arrays
    """The ``.grad`` of each parameter the optimiser owns, as it stepped (zeros where ``None``)."""
    missing: tuple[int, ...]
    """The parameters whose ``.grad`` was ``None`` (the optimiser skips them)."""
    before: dict[str, Arrays]
    """Every network's parameters just before the step."""
    after: dict[str, Arrays] | None = None
    """... and just after; ``None`` if the step raised."""


@dataclass
class CallRecord:
    """One call of the user's step."""

    start: dict[str, Arrays]
    events: list[StepEvent] = field(default_factory=list)
    end: dict[str, Arrays] = field(default_factory=dict)
    leftover: dict[str, Arrays] = field(default_factory=dict)
    """The ``.grad`` each online network holds after the call (zeros where ``None``)."""
    target_grads: tuple[str, ...] = ()
    """Target networks whose parameters hold a ``.grad`` after the call."""

    def event(self, optimizer: str) -> StepEvent | None:
        """The first step of ``optimizer`` in this call."""
        return next((e for e in self.events if e.optimizer == optimizer), None)

    def after(self, optimizer: str, network: str) -> Arrays:
        """``network``'s parameters after ``optimizer`` stepped (at the start, if it did not)."""
        event = self.event(optimizer)
        if event is None or event.after is None:
            return self.start[network]
        return event.after[network]


@dataclass
class Trajectory:
    """Every call of one run."""

    calls: list[CallRecord] = field(default_factory=list)
