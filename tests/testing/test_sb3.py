"""Proof on real code: Stable-Baselines3's ``polyak_update`` passes the kit through a two-line adapter,
and passing its arguments in the wrong order is caught and named."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import pytest

pytest.importorskip("torch")
pytest.importorskip("stable_baselines3")

import torch
from stable_baselines3.common.utils import polyak_update

from rlverify.testing import EquationMismatch, check_equation

# Stable-Baselines3's own code through the kit (nox -s slow).
pytestmark = [pytest.mark.needs_torch, pytest.mark.slow]

Tensor = torch.Tensor


def sb3_soft_update(target: Sequence[Tensor], online: Sequence[Tensor], *, tau: float) -> None:
    # SB3 takes (params, target_params, tau): the online parameters first.
    polyak_update(online, target, tau)


def sb3_hard_update(target: Sequence[Tensor], online: Sequence[Tensor]) -> None:
    polyak_update(online, target, 1.0)  # SB3: "tau=1 corresponds to copying"


def test_sb3_polyak_update_is_a_correct_soft_update() -> None:
    report = check_equation("soft_update", sb3_soft_update, max_examples=100)
    assert report.dtypes == ("float32", "float64")


def test_sb3_polyak_update_with_tau_one_is_a_correct_hard_update() -> None:
    check_equation("hard_update", sb3_hard_update, max_examples=50)


def test_sb3_polyak_update_with_our_argument_order_updates_the_online_network() -> None:
    def no_adapter(target: Sequence[Tensor], online: Sequence[Tensor], *, tau: float) -> None:
        polyak_update(target, online, tau)

    with pytest.raises(EquationMismatch) as caught:
        check_equation("soft_update", no_adapter, max_examples=50)
    assert caught.value.bugs == ("updates_online",)
    assert "SB3's polyak_update takes the online parameters first" in str(caught.value)


def _td3(**options: Any) -> Any:
    import stable_baselines3

    return stable_baselines3.TD3("MlpPolicy", "Pendulum-v1", device="cpu", **options)


def test_sb3_td3_train_is_a_correct_td3_step_with_the_kits_noise() -> None:
    from rlverify.testing.adapters import sb3

    report = sb3.td3(_td3()).check(max_examples=30)
    assert report.algorithm == "td3"
    assert report.actor_gradient_at == "the updated critic"


def test_the_sb3_td3_adapter_refuses_ddpg_and_other_critic_counts() -> None:
    import stable_baselines3

    from rlverify.testing.adapters import sb3

    with pytest.raises(TypeError, match=r"must be a stable_baselines3\.TD3, got DDPG"):
        sb3.td3(stable_baselines3.DDPG("MlpPolicy", "Pendulum-v1", device="cpu"))
    with pytest.raises(ValueError, match="n_critics=3"):
        sb3.td3(_td3(policy_kwargs={"n_critics": 3}))
