"""What a :func:`~rlverify.testing.check_update` call declares beyond the defaults, checked before
anything runs: the library the step comes from, SAC's temperature loss and log-det ε, a critic-loss
scale, a DQN step's own target update. Each bad value is one :class:`~rlverify.errors.ConfigError`
naming the argument and the value."""

from __future__ import annotations

from dataclasses import fields
from typing import Any

from rlverify.errors import ConfigError
from rlverify.registry.steps.algorithms import step_algorithm
from rlverify.registry.steps.common import LIBRARIES, library_key
from rlverify.registry.steps.wiring import TargetUpdate
from rlverify.testing.conventions import Conventions
from rlverify.testing.update.expectation import is_critic_optimizer

__all__ = [
    "check_critic_scale",
    "check_target_update",
    "declared_clauses",
    "declared_library",
    "declared_log_det",
    "declared_temperature",
]


def declared_library(library: object) -> str | None:
    if library is None:
        return None
    key = library_key(library) if isinstance(library, str) else None
    if key is None:
        raise ConfigError(
            f"library must be one of {', '.join(repr(name) for name in LIBRARIES)} or None, "
            f"got {library!r}"
        )
    return key


def declared_temperature(algorithm: str, temperature_loss: object) -> dict[str, Any]:
    if temperature_loss is None:
        return {}
    wiring = step_algorithm(algorithm).wiring
    if "temperature_loss" not in {f.name for f in fields(wiring)}:
        raise ConfigError(f"temperature_loss does not apply to {algorithm!r}: its step has none")
    if temperature_loss not in ("log_alpha", "alpha"):
        raise ConfigError(
            f"temperature_loss must be 'log_alpha' or 'alpha', got {temperature_loss!r}"
        )
    return {"temperature_loss": temperature_loss}


def declared_clauses(declared: dict[str, Any]) -> tuple[str, ...]:
    """The report's clauses for the formula conventions a check was told of."""
    clauses = []
    if declared.get("temperature_loss") == "alpha":
        clauses.append("the temperature loss in CleanRL's form −α·(log π + H̄), as declared")
    if declared.get("log_det_epsilon") is not None:
        clauses.append(
            f"every log π with log(1 − tanh² u + {declared['log_det_epsilon']:.3g}) as its tanh "
            "correction, as declared"
        )
    return tuple(clauses)


def declared_log_det(algorithm: str, log_det_epsilon: object) -> dict[str, Any]:
    if log_det_epsilon is None:
        return {}
    wiring = step_algorithm(algorithm).wiring
    if "log_det_epsilon" not in {f.name for f in fields(wiring)}:
        raise ConfigError(
            f"log_det_epsilon does not apply to {algorithm!r}: its step has no log-density"
        )
    if (
        isinstance(log_det_epsilon, bool)
        or not isinstance(log_det_epsilon, (int, float))
        or not (0.0 < log_det_epsilon < 1.0)
    ):
        raise ConfigError(
            f"log_det_epsilon must be a number in (0, 1) or None, got {log_det_epsilon!r}"
        )
    return {"log_det_epsilon": float(log_det_epsilon)}


def check_critic_scale(algorithm: str, layout: Conventions) -> None:
    if layout.critic_loss_scale == 1.0:
        return
    record = step_algorithm(algorithm)
    if not any(is_critic_optimizer(name) for form in record.forms for name in form.optimizers):
        raise ConfigError(
            f"Conventions(critic_loss_scale=...) does not apply to {algorithm!r}: its step has "
            "no critic"
        )


def check_target_update(algorithm: str, target_update: object) -> None:
    if target_update is None:
        return
    if not isinstance(target_update, TargetUpdate):
        raise ConfigError(
            "target_update must be a rlverify.testing.TargetUpdate (TargetUpdate(tau=0.01), "
            f"TargetUpdate(every=100)) or None, got {type(target_update).__name__}"
        )
    record = step_algorithm(algorithm)
    if record.updates_targets:
        raise ConfigError(
            f"target_update={target_update!r} does not apply to {algorithm!r}: its step "
            "soft-updates its targets with the tau it is given, and the kit checks that already"
        )
