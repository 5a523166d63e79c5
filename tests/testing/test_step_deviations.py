"""What a failing step check names beyond the record's wiring bugs (issue 22, items 1 to 3): a
gradient scaled by B, 2, ½ or −1, an element-wise clamp (and the convention that declares one),
a correct step of a sibling algorithm, and every independent deviation in the order found."""

from __future__ import annotations

from typing import Any

import pytest

torch = pytest.importorskip("torch")

import torch.nn.functional as F  # noqa: E402, N812

from rlverify.testing import Conventions, UpdateMismatch, check_update  # noqa: E402
from rlverify.testing.update import Batch  # noqa: E402
from tests.testing import correct_steps as cs  # noqa: E402

pytestmark = pytest.mark.needs_torch


def _ddpg_step(batch: Batch, *, reduce: str, done: str = "terminated", **k: Any) -> None:
    actor, critic = k["actor"], k["critic"]
    ends = batch.terminated if done == "terminated" else batch.terminated | batch.truncated
    with torch.no_grad():
        next_q = k["critic_target"](
            batch.next_observations, k["actor_target"](batch.next_observations)
        )
        y = batch.rewards + k["gamma"] * (~ends) * next_q.squeeze(1)
    q = critic(batch.observations, batch.actions).squeeze(1)
    k["critic_optimizer"].zero_grad()
    F.mse_loss(q, y).backward()
    k["critic_optimizer"].step()
    policy_q = critic(batch.observations, actor(batch.observations))
    actor_loss = -(policy_q.sum() if reduce == "sum" else policy_q.mean())
    k["actor_optimizer"].zero_grad()
    actor_loss.backward()
    k["actor_optimizer"].step()
    with torch.no_grad():
        for online, target in ((actor, k["actor_target"]), (critic, k["critic_target"])):
            for p, t in zip(online.parameters(), target.parameters(), strict=True):
                t.lerp_(p, k["tau"])


def ddpg_actor_loss_summed(batch: Batch, **k: Any) -> None:
    _ddpg_step(batch, reduce="sum", **k)


def ddpg_summed_and_truncation_as_terminal(batch: Batch, **k: Any) -> None:
    _ddpg_step(batch, reduce="sum", done="either", **k)


def _dqn_step(batch: Batch, *, clamp: float | None, scale: float = 1.0, **k: Any) -> None:
    q_network, optimizer = k["q_network"], k["optimizer"]
    with torch.no_grad():
        next_q = k["target_network"](batch.next_observations).max(dim=1).values
        y = batch.rewards + k["gamma"] * (~batch.terminated) * next_q
    q = q_network(batch.observations).gather(1, batch.actions[:, None])[:, 0]
    optimizer.zero_grad()
    (scale * F.mse_loss(q, y)).backward()
    if clamp is not None:
        for p in q_network.parameters():  # PyTorch's DQN tutorial clamps this way
            p.grad.clamp_(-clamp, clamp)
    optimizer.step()


def dqn_grad_clamped(batch: Batch, **k: Any) -> None:
    _dqn_step(batch, clamp=0.05, **k)


def dqn_loss_halved(batch: Batch, **k: Any) -> None:
    _dqn_step(batch, clamp=None, scale=0.5, **k)


def dqn_loss_halved_and_clamped(batch: Batch, **k: Any) -> None:
    _dqn_step(batch, clamp=0.05, scale=0.5, **k)


@pytest.mark.slow
def test_an_actor_loss_summed_instead_of_averaged_is_named_with_the_batch_size() -> None:
    with pytest.raises(UpdateMismatch) as caught:
        check_update("ddpg", ddpg_actor_loss_summed, max_examples=30)
    error = caught.value
    assert error.bugs == ("gradient_times_batch_size",), str(error)
    B = error.case.batch_size if error.case is not None else None
    assert f"exactly {B}× the reference's (B = {B})" in error.diagnosis[0].evidence
    assert "a sum where the mean belongs" in error.diagnosis[0].evidence
    assert "does not fit either" not in str(error).split("Diagnosis")[-1]


@pytest.mark.slow
def test_a_halved_loss_is_named() -> None:
    with pytest.raises(UpdateMismatch) as caught:
        check_update("dqn", dqn_loss_halved, max_examples=30)
    assert caught.value.bugs == ("gradient_halved",), str(caught.value)


@pytest.mark.slow
def test_an_undeclared_element_wise_clamp_is_named_and_a_declared_one_passes() -> None:
    with pytest.raises(UpdateMismatch) as caught:
        check_update("dqn", dqn_grad_clamped, max_examples=30)
    error = caught.value
    assert error.bugs == ("gradient_clamped_by_value",), str(error)
    assert "±0.05" in error.diagnosis[0].evidence
    assert "Conventions(clip_grad_value=0.05)" in error.diagnosis[0].fix
    report = check_update(
        "dqn", dqn_grad_clamped, max_examples=30, conventions=Conventions(clip_grad_value=0.05)
    )
    assert "clamped element-wise to ±0.05" in str(report)


@pytest.mark.slow
def test_a_declared_clamp_that_the_step_does_not_make_fails() -> None:
    with pytest.raises(UpdateMismatch):
        check_update(
            "dqn", cs.dqn_step, max_examples=30, conventions=Conventions(clip_grad_value=0.05)
        )


def test_clip_grad_value_must_be_positive_and_is_no_equation_option() -> None:
    from rlverify.errors import ConfigError
    from rlverify.testing import check_equation

    with pytest.raises(ValueError, match="clip_grad_value"):
        Conventions(clip_grad_value=0.0)
    with pytest.raises(ConfigError, match="clip_grad_value"):
        check_equation(
            "dqn_loss", lambda *a, **k: None, conventions=Conventions(clip_grad_value=1.0)
        )


def test_a_double_dqn_step_checked_as_dqn_points_at_double_dqn() -> None:
    with pytest.raises(UpdateMismatch) as caught:
        check_update("dqn", cs.double_dqn_step, max_examples=30)
    error = caught.value
    assert error.bugs == ("wrong_algorithm",), str(error)
    assert 'check_update("double_dqn", ...)' in error.diagnosis[0].fix
    assert "correct double_dqn step" in error.diagnosis[0].title


def test_a_ddpg_step_checked_as_td3_points_at_ddpg() -> None:
    with pytest.raises(UpdateMismatch) as caught:
        check_update("td3", cs.ddpg_step)
    error = caught.value
    assert error.kind == "signature"
    assert error.bugs == ("signature", "wrong_algorithm"), str(error)
    assert 'check_update("ddpg", ...)' in str(error)


def td3_counted_from_zero_and_unclipped(batch: Batch, **k: Any) -> None:
    """Tianshou 2.1.0's TD3 as shipped, in miniature: its actor counter starts at 0, and its
    smoothed target action is not clipped to the action bounds."""
    actor, critics = k["actor"], (k["critic_1"], k["critic_2"])
    with torch.no_grad():
        noise = k["noise"].clamp(-k["noise_clip"], k["noise_clip"])
        a = k["actor_target"](batch.next_observations) + noise
        next_q = torch.min(
            k["critic_1_target"](batch.next_observations, a),
            k["critic_2_target"](batch.next_observations, a),
        ).squeeze(1)
        y = batch.rewards + k["gamma"] * (~batch.terminated) * next_q
    loss: Any = sum(F.mse_loss(c(batch.observations, batch.actions).squeeze(1), y) for c in critics)
    k["critic_optimizer"].zero_grad()
    loss.backward()
    k["critic_optimizer"].step()
    if (k["n_updates"] - 1) % k["policy_delay"] == 0:
        actor_loss = -k["critic_1"](batch.observations, actor(batch.observations)).mean()
        k["actor_optimizer"].zero_grad()
        actor_loss.backward()
        k["actor_optimizer"].step()
        with torch.no_grad():
            pairs = [(actor, k["actor_target"])] + [
                (k[f"critic_{i}"], k[f"critic_{i}_target"]) for i in (1, 2)
            ]
            for online, target in pairs:
                for p, t in zip(online.parameters(), target.parameters(), strict=True):
                    t.lerp_(p, k["tau"])


# The two slow checks below do not shrink: which deviations are named, and in which order, is the
# searches' verdict, which shrinking leaves as it is (and shrinking is most of a failing TD3 check's
# time). test_a_scaled_gradient_that_is_also_clamped_names_both names two deviations on shrunk cases.
@pytest.mark.slow
def test_a_step_with_two_deviations_names_both_in_the_order_found() -> None:
    with pytest.raises(UpdateMismatch) as caught:
        check_update("td3", td3_counted_from_zero_and_unclipped, max_examples=40, shrink=False)
    error = caught.value
    assert error.bugs == ("policy_delay_miscounted", "target_action_not_clipped"), str(error)
    assert len(error.deviations) == 1
    text = str(error)
    assert "Deviation 2, found with [policy_delay_miscounted] absorbed in the model" in text


@pytest.mark.slow
def test_two_deviations_in_two_optimisers_are_both_named() -> None:
    """The critic's target treats truncations as terminal and the actor's loss is summed: neither
    bug alone reproduces the whole step, each reproduces its optimiser's gradients."""
    with pytest.raises(UpdateMismatch) as caught:
        check_update("ddpg", ddpg_summed_and_truncation_as_terminal, max_examples=40, shrink=False)
    error = caught.value
    assert set(error.bugs) == {"truncation_as_terminal", "gradient_times_batch_size"}, str(error)
    assert len(error.deviations) == 1


def test_a_scaled_gradient_that_is_also_clamped_names_both() -> None:
    with pytest.raises(UpdateMismatch) as caught:
        check_update("dqn", dqn_loss_halved_and_clamped, max_examples=40)
    error = caught.value
    assert error.bugs == ("gradient_halved", "gradient_clamped_by_value"), str(error)
    assert "before its clamp (named next)" in error.diagnosis[0].evidence
