"""The conformance kit: check your own implementation of an equation against the reference.

- :func:`check_equation` drives an implementation with the registry's Hypothesis strategies, checks
  its values and its contract (shapes, gradients, in-place updates) and raises
  :class:`EquationMismatch`, with the minimal failing input and a diagnosis, when it disagrees.
- :mod:`rlverify.testing.strategies` holds the public Hypothesis strategies of the equations' inputs
  (transitions, Q-value batches, MLP parameter sets, ...), for properties of your own.
- :func:`check_update` checks a whole update step (DQN, Double DQN, DDPG) the same way: the gradient
  each optimiser applied, the target networks after the step, what else the step wrote, and raises
  :class:`UpdateMismatch` with a diagnosis from :mod:`rlverify.registry.steps.hypotheses`. A step
  that declares a ``context`` keyword is handed a :class:`StepContext` each call: the spaces, the
  call number and the kit's noise (:class:`StepNoise`), to install where a library draws its own.
- :class:`Conventions` says which layout an implementation or a step takes its inputs in, for
  code written to other libraries' conventions (``[B, 1]`` columns, float dones, a done mask,
  modules for target updates); both checks take it. :class:`TargetUpdate` declares the target
  update a DQN step makes inside itself.
- :func:`check_storage` checks what a collection loop stored from :class:`ScriptedEnv` (known
  rewards, terminations and time-limit truncations) against what the env did, and the update step
  run on it against the true transitions.

The kit sits on the registry (:mod:`rlverify.registry`), which knows nothing of it, and imports in
any order. Importing it loads no torch: the function-level checker (``rlverify.testing.equation``)
imports torch when a check runs on the torch backend, and the step checker
(``rlverify.testing.update``, torch throughout) and the storage check
(``rlverify.testing.scripted_env``, ``rlverify.testing.storage_check``) load on first use of one of
their names. The two checkers are sibling packages on a shared core (``rlverify.testing._core``)
and never import each other.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from rlverify.registry.steps.wiring import TargetUpdate
from rlverify.testing import strategies
from rlverify.testing.conventions import Conventions
from rlverify.testing.equation import (
    CheckReport,
    Diagnosis,
    EquationMismatch,
    Failure,
    check_equation,
)

if TYPE_CHECKING:
    from rlverify.testing.scripted_env import Episode, ScriptedEnv, Transition
    from rlverify.testing.storage_check import (
        StorageMismatch,
        StorageProblem,
        StorageReport,
        check_storage,
    )
    from rlverify.testing.update import (
        Batch,
        StepContext,
        StepDiagnosis,
        StepNoise,
        UpdateMismatch,
        UpdateReport,
        check_update,
    )

_LAZY = {
    "Episode": "rlverify.testing.scripted_env",
    "ScriptedEnv": "rlverify.testing.scripted_env",
    "StorageMismatch": "rlverify.testing.storage_check",
    "StorageProblem": "rlverify.testing.storage_check",
    "Transition": "rlverify.testing.scripted_env",
    "StorageReport": "rlverify.testing.storage_check",
    "check_storage": "rlverify.testing.storage_check",
    "Batch": "rlverify.testing.update",
    "StepContext": "rlverify.testing.update",
    "StepDiagnosis": "rlverify.testing.update",
    "StepNoise": "rlverify.testing.update",
    "UpdateMismatch": "rlverify.testing.update",
    "UpdateReport": "rlverify.testing.update",
    "check_update": "rlverify.testing.update",
}
"""Names loaded on first use: the step checker's (with torch) and the storage check's (with
Gymnasium; its step check loads torch when it runs)."""

__all__ = [
    "Batch",
    "CheckReport",
    "Conventions",
    "Diagnosis",
    "Episode",
    "EquationMismatch",
    "Failure",
    "ScriptedEnv",
    "StepContext",
    "StepDiagnosis",
    "StepNoise",
    "StorageMismatch",
    "StorageProblem",
    "StorageReport",
    "TargetUpdate",
    "Transition",
    "UpdateMismatch",
    "UpdateReport",
    "check_equation",
    "check_storage",
    "check_update",
    "strategies",
]


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'rlverify.testing' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
