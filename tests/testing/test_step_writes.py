"""What a step may not write, seen wherever it writes it: an optimiser's settings changed for its
``step()`` and restored after it, a ``step()`` that moves the weights otherwise than its optimiser
would, and an earlier call's batch written during a later call."""

from __future__ import annotations

from typing import Any

import pytest

pytest.importorskip("torch")

import torch
from torch import nn

from rlverify.testing import UpdateMismatch, check_update
from rlverify.testing.update import Batch
from tests.testing.correct_steps import dqn_step

pytestmark = pytest.mark.needs_torch


def halves_the_learning_rate_for_its_step(batch: Batch, *, optimizer: Any, **rest: Any) -> None:
    """The parameters move half as far as the optimiser the kit built would move them; at the
    end of the call the settings are as they were."""
    saved = [group["lr"] for group in optimizer.param_groups]
    for group in optimizer.param_groups:
        group["lr"] = group["lr"] / 2
    dqn_step(batch, optimizer=optimizer, **rest)
    for group, lr in zip(optimizer.param_groups, saved, strict=True):
        group["lr"] = lr


def test_a_setting_changed_for_the_step_and_restored_is_named() -> None:
    with pytest.raises(UpdateMismatch) as caught:
        check_update("dqn", halves_the_learning_rate_for_its_step, max_examples=10)
    assert caught.value.bugs[0] == "optimizer_settings_changed", caught.value.bugs
    assert "changed optimizer's 'lr'" in caught.value.problem


def writes_into_the_batch_before(batch: Batch, *, q_network: nn.Module, **rest: Any) -> None:
    """Keeps the previous call's batch (a replay list, say) and zeroes its rewards during the
    next call; each call's own batch is left alone while that call runs."""
    kept = writes_into_the_batch_before.__dict__.setdefault("kept", [])
    if kept:
        kept.pop().rewards.zero_()
    dqn_step(batch, q_network=q_network, **rest)
    kept.append(batch)


def test_an_earlier_calls_batch_written_later_is_named() -> None:
    with pytest.raises(UpdateMismatch) as caught:
        check_update("dqn", writes_into_the_batch_before, max_examples=10)
    assert caught.value.bugs[0] == "modifies_batch", caught.value.bugs
    assert "call 2 modified batch.rewards of call 1 in place" in caught.value.problem


def _halves_the_gradients(optimizer: Any, args: Any, kwargs: Any) -> None:
    del args, kwargs
    for group in optimizer.param_groups:
        for parameter in group["params"]:
            parameter.grad.mul_(0.5)


def _shrinks_the_weights(optimizer: Any, args: Any, kwargs: Any) -> None:
    del args, kwargs
    with torch.no_grad():
        for group in optimizer.param_groups:
            for parameter in group["params"]:
                parameter.mul_(0.999)


@pytest.mark.parametrize(
    "hook", [_halves_the_gradients, _shrinks_the_weights], ids=["pre-hook", "post-hook"]
)
def test_a_step_hook_that_changes_what_step_does_is_named(hook: Any) -> None:
    """A hook on the optimiser that halves the gradients after the kit has read them, or one that
    shrinks the weights once ``step()`` has moved them: the gradients are right and no weight
    changes outside ``step()``, but the optimiser, replayed on a copy with the same gradients,
    state and settings, moves them otherwise."""

    def hooked(batch: Batch, *, optimizer: Any, **rest: Any) -> None:
        register = (
            optimizer.register_step_pre_hook
            if hook is _halves_the_gradients
            else optimizer.register_step_post_hook
        )
        handle = register(hook)
        try:
            dqn_step(batch, optimizer=optimizer, **rest)
        finally:
            handle.remove()

    with pytest.raises(UpdateMismatch) as caught:
        check_update("dqn", hooked, max_examples=10)
    assert caught.value.bugs[0] == "optimizer_step_altered", caught.value.bugs
    assert "optimizer.step() moved the parameters otherwise" in caught.value.problem


@pytest.mark.parametrize(
    "optimizer",
    [
        lambda p: torch.optim.Adam(p, lr=1e-2),
        lambda p: torch.optim.SGD(p, lr=0.05, momentum=0.9, nesterov=True),
        lambda p: torch.optim.AdamW(p, lr=1e-2, weight_decay=0.1, amsgrad=True),
        lambda p: torch.optim.RMSprop(p, lr=1e-2),
    ],
    ids=["adam", "sgd-nesterov", "adamw-amsgrad", "rmsprop"],
)
def test_an_untouched_step_agrees_with_its_replay_for_stateful_optimisers(optimizer: Any) -> None:
    """The replay carries the optimiser's state (moments, momentum buffers) from call to call: a
    correct step passes with the optimisers a user would pass."""
    check_update("dqn", dqn_step, optimizer=optimizer, max_examples=10)
