"""Check a CleanRL-style DQN update step with ``rlverify.testing.check_update``.

``check_update`` builds small networks and an optimiser, calls your step on replay batches it
draws (time limits, terminal states, batches of one), and judges every gradient and every
parameter the step changed against rlverify's reference. It returns a report when the step is
right and raises ``UpdateMismatch`` (an ``AssertionError``) with the minimal failing batch and the
name of the bug when it is not.

Run it (after ``pip install -e ".[train]"``)::

    python examples/check_a_cleanrl_style_step.py

It checks the step twice: first as written (look for "agrees with the reference"), then with one
planted bug, the TD target taken from the online network instead of the target network (look for
the diagnosis ``[target_from_online_network]`` and its fix line).
"""

from __future__ import annotations

import torch
from torch.nn.functional import mse_loss

from rlverify.testing import Batch, UpdateMismatch, check_update


def dqn_step(
    batch: Batch,
    *,
    q_network: torch.nn.Module,
    target_network: torch.nn.Module,
    optimizer: torch.optim.Optimizer,
    gamma: float,
) -> None:
    """One DQN gradient step, as CleanRL's dqn.py writes its update block."""
    with torch.no_grad():
        target_max = target_network(batch.next_observations).max(dim=1).values
        # Gymnasium's `terminated` alone: a time-limit truncation still bootstraps.
        td_target = batch.rewards + gamma * target_max * (1 - batch.terminated.float())
    old_val = q_network(batch.observations).gather(1, batch.actions[:, None]).squeeze(1)
    loss = mse_loss(td_target, old_val)
    optimizer.zero_grad()
    loss.backward()
    optimizer.step()


def dqn_step_with_a_bug(
    batch: Batch,
    *,
    q_network: torch.nn.Module,
    target_network: torch.nn.Module,  # noqa: ARG001  (left unused: that is the bug)
    optimizer: torch.optim.Optimizer,
    gamma: float,
) -> None:
    """The same step with one planted bug: the target is bootstrapped from the online network."""
    with torch.no_grad():
        target_max = q_network(batch.next_observations).max(dim=1).values  # the bug
        td_target = batch.rewards + gamma * target_max * (1 - batch.terminated.float())
    old_val = q_network(batch.observations).gather(1, batch.actions[:, None]).squeeze(1)
    loss = mse_loss(td_target, old_val)
    optimizer.zero_grad()
    loss.backward()
    optimizer.step()


def main() -> None:
    torch.set_num_threads(1)  # tiny networks: one thread is much faster on a shared CPU

    print("== the step as written ==")
    report = check_update("dqn", dqn_step)
    print(report)

    print()
    print("== the same step with a planted bug ==")
    try:
        check_update("dqn", dqn_step_with_a_bug)
    except UpdateMismatch as error:
        # In a pytest test you would let it raise: it is an AssertionError and fails the test.
        print(error)
        print()
        print("named bugs:", ", ".join(error.bugs))
    else:
        raise SystemExit("the planted bug was not found")


if __name__ == "__main__":
    main()
