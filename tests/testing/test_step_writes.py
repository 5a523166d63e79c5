"""What a step may not write, seen wherever it writes it: an optimiser's settings changed for its
``step()`` and restored after it, and an earlier call's batch written during a later call."""

from __future__ import annotations

from typing import Any

import pytest

pytest.importorskip("torch")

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
