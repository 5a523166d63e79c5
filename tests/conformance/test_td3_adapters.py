"""The Tianshou and TorchRL TD3 adapters hand the libraries' real updates to check_update in the
form each fits: Tianshou's two critic optimisers, TorchRL's one (nox -s conformance)."""

from __future__ import annotations

import pytest

pytestmark = [pytest.mark.conformance, pytest.mark.needs_torch]


def test_tianshou_td3_as_shipped_deviates_in_its_delay_counter_and_in_the_action_clip() -> None:
    pytest.importorskip("tianshou")
    from rlverify.testing import UpdateMismatch
    from rlverify.testing.adapters import tianshou
    from rlverify.testing.update.check import critic_optimizers

    adapter = tianshou.td3()
    assert adapter.algorithm == "td3"
    assert critic_optimizers("td3", adapter.step) == 2
    with pytest.raises(UpdateMismatch) as caught:
        adapter.check(max_examples=30, shrink=False)
    error = caught.value
    assert error.kind == "structure"
    assert error.bugs == ("policy_delay_miscounted", "target_action_not_clipped"), str(error)
    (second,) = error.deviations
    assert second.kind == "value"
    assert "critic_1_optimizer applied to critic_1" in second.problem
    assert "reproduces every gradient and every network" in second.diagnosis[0].evidence
    # the adapter says its library: each fix is in Tianshou's own terms
    delay, clip = error.diagnosis[0], second.diagnosis[0]
    assert "self._cnt" in delay.fix and "algorithm._cnt = 1" in delay.fix, delay.fix
    assert "_target_q_compute_action" in clip.fix, clip.fix


def test_torchrl_td3loss_agrees_in_the_one_optimiser_form_with_the_actor_at_the_updated_critic() -> (
    None
):
    pytest.importorskip("torchrl")
    from rlverify.testing.adapters import torchrl
    from rlverify.testing.update.check import critic_optimizers

    adapter = torchrl.td3()
    assert critic_optimizers("td3", adapter.step) == 1
    report = adapter.check(max_examples=30)
    assert report.order == "critic_optimizer; or critic_optimizer, then actor_optimizer"
    assert report.actor_gradient_at == "the updated critic"
    assert torchrl.td3(loss_function="smooth_l1").options == {"loss": "huber"}


def test_tianshous_default_dqn_checked_as_dqn_points_at_double_dqn() -> None:
    """Tianshou's DQN is Double DQN unless is_double=False: checked as "dqn", the kit says which
    algorithm the step is (issue 22)."""
    pytest.importorskip("tianshou")
    from rlverify.testing import UpdateMismatch, check_update
    from rlverify.testing.adapters import tianshou

    adapter = tianshou.dqn(is_double=True)
    with pytest.raises(UpdateMismatch) as caught:
        check_update("dqn", adapter.step, max_examples=30, shrink=False, **adapter.options)
    error = caught.value
    assert error.bugs == ("wrong_algorithm",), str(error)
    assert 'check_update("double_dqn", ...)' in error.diagnosis[0].fix
