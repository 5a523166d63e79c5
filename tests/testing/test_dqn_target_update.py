"""A DQN step that updates its target network inside itself, declared as such:
``check_update("dqn", step, target_update=TargetUpdate(...))``.

rlverify's own CartPole preset soft-updates its target with τ = 0.01 after every gradient step; a
user who wraps the gradient step and that update in one function must be able to check it. The
kit predicts the target network after each call (a blend toward the online weights after the
call's step, or before it, on the calls the declaration names) and names the ways a step gets a
declared update wrong.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import pytest

pytest.importorskip("torch")

import torch
from torch import nn

from rlverify.errors import ConfigError
from rlverify.testing import TargetUpdate, UpdateMismatch, check_update
from rlverify.testing.update import Batch
from tests.testing.correct_steps import double_dqn_step, dqn_step

pytestmark = pytest.mark.needs_torch

Step = Callable[..., None]


def _blend(target: nn.Module, online: nn.Module, tau: float) -> None:
    with torch.no_grad():
        for t, o in zip(target.parameters(), online.parameters(), strict=True):
            t.lerp_(o, tau)


def updating(
    gradient_step: Step, tau: float, *, every: int = 1, before: bool = False, swap: bool = False
) -> Step:
    """``gradient_step`` with a target update inside: ``tau`` (or ``1 − tau`` with ``swap``) on
    every ``every``-th call, counted across all calls, before or after the gradient step."""
    calls = [0]

    def step(batch: Batch, *, q_network: nn.Module, target_network: nn.Module, **rest: Any) -> None:
        calls[0] += 1
        due = calls[0] % every == 0
        blend = 1.0 - tau if swap else tau
        if before and due:
            _blend(target_network, q_network, blend)
        gradient_step(batch, q_network=q_network, target_network=target_network, **rest)
        if not before and due:
            _blend(target_network, q_network, blend)

    return step


def _mismatch(step: Step, algorithm: str = "dqn", **options: Any) -> UpdateMismatch:
    with pytest.raises(UpdateMismatch) as caught:
        check_update(algorithm, step, max_examples=30, **options)
    return caught.value


@pytest.mark.parametrize("algorithm", ["dqn", "double_dqn"])
def test_a_step_that_soft_updates_its_target_passes_when_declared(algorithm: str) -> None:
    """The soft update of rlverify's CartPole preset (τ = 0.01 after each gradient step) inside
    the step: declared, it passes, and the report says what was checked of the target."""
    gradient_step = dqn_step if algorithm == "dqn" else double_dqn_step
    report = check_update(
        algorithm,
        updating(gradient_step, 0.01),
        max_examples=30,
        target_update=TargetUpdate(tau=0.01),
    )
    assert any("soft-updated (τ = 0.01)" in clause for clause in report.checks), report.checks


def test_undeclared_the_same_step_fails_and_the_fix_says_how_to_declare_it() -> None:
    """Undeclared, the update is a changed target: named, with the τ the change fits and the
    declaration that would make it right."""
    error = _mismatch(updating(dqn_step, 0.01))
    assert "target_changed" in error.bugs
    named = next(d for d in error.diagnosis if d.bug == "target_changed")
    assert "target_update=TargetUpdate(tau=0.01)" in named.fix
    assert "TargetUpdate(every=N)" in named.fix
    assert "as a soft update with τ ≈ 0.01 would (declare TargetUpdate(tau=0.01)" in named.evidence


def test_an_undeclared_copy_is_named_as_a_copy() -> None:
    error = _mismatch(updating(dqn_step, 1.0))
    named = next(d for d in error.diagnosis if d.bug == "target_changed")
    assert "it became a copy of the online network after the call" in named.evidence


@pytest.mark.parametrize("every", [2, 3])
def test_a_copy_every_n_calls_passes_when_declared(every: int) -> None:
    """A hard copy every N calls, counted by the step itself across the kit's calls: the kit calls
    it a multiple of N times per example, so its count lines up with the prediction."""
    step = updating(dqn_step, 1.0, every=every)
    check_update("dqn", step, max_examples=30, target_update=TargetUpdate(every=every))


def test_stable_baselines3s_order_passes_when_declared_and_is_named_when_not() -> None:
    """Stable-Baselines3 moves the target (in ``_on_step``) before the gradient step (``train``),
    whose target then uses the moved network: right when declared with ``order="before"``, and
    named as the other order when declared with the default."""
    step = updating(dqn_step, 0.05, before=True)
    check_update("dqn", step, max_examples=30, target_update=TargetUpdate(tau=0.05, order="before"))
    error = _mismatch(updating(dqn_step, 0.05, before=True), target_update=TargetUpdate(tau=0.05))
    assert error.bugs[0] == "declared_target_update_order", error.bugs


@pytest.mark.parametrize(
    ("step", "declared", "bug"),
    [
        (dqn_step, TargetUpdate(tau=0.01), "declared_target_update_skipped"),
        (
            updating(dqn_step, 0.01, swap=True),
            TargetUpdate(tau=0.01),
            "declared_target_update_swapped_tau",
        ),
        (updating(dqn_step, 1.0), TargetUpdate(every=2), "declared_target_update_every_call"),
        (updating(dqn_step, 1.0, every=2), TargetUpdate(tau=0.2, every=2), None),
    ],
    ids=["skipped", "swapped-tau", "every-call", "copy-where-soft-declared"],
)
def test_a_declared_update_made_wrong_is_caught_and_named(
    step: Step, declared: TargetUpdate, bug: str | None
) -> None:
    error = _mismatch(step, target_update=declared)
    assert "target_network" in error.problem
    assert "target_changed" not in error.bugs
    if bug is not None:
        assert error.bugs[0] == bug, error.bugs


@pytest.mark.parametrize(
    ("arguments", "message"),
    [
        ({"tau": 0.0}, r"^tau must be in \(0, 1\], got 0\.0$"),
        ({"tau": 1.5}, r"^tau must be in \(0, 1\], got 1\.5$"),
        ({"tau": float("nan")}, r"^tau must be in \(0, 1\], got nan$"),
        ({"every": 0}, r"^every must be a whole number of calls, at least 1, got 0$"),
        ({"every": 2.0}, r"^every must be a whole number of calls, at least 1, got 2\.0$"),
        ({"order": "during"}, r"^order must be 'after' or 'before', got 'during'$"),
    ],
)
def test_a_bad_declaration_names_the_argument(arguments: dict[str, Any], message: str) -> None:
    with pytest.raises(ValueError, match=message):
        TargetUpdate(**arguments)


def test_a_declaration_where_it_does_not_apply_is_one_config_error() -> None:
    """DDPG's and TD3's steps soft-update their targets with the τ they are given: a declaration
    there is refused, naming it; so is a declaration of another type."""
    from tests.testing.correct_steps import ddpg_step

    with pytest.raises(ConfigError, match=r"does not apply to 'ddpg'"):
        check_update("ddpg", ddpg_step, target_update=TargetUpdate(tau=0.01))
    with pytest.raises(
        ConfigError, match=r"^target_update must be a rlverify\.testing\.TargetUpdate"
    ):
        check_update("dqn", dqn_step, target_update=0.01)  # type: ignore[arg-type]
