"""The SAC adapters hand the libraries' real updates to check_update in the form each fits, with
each library's conventions read from its code (nox -s conformance)."""

from __future__ import annotations

import pytest

pytestmark = [pytest.mark.conformance, pytest.mark.needs_torch]


def test_sb3s_sac_adapter_reads_its_form_and_its_epsilon_from_the_model() -> None:
    stable_baselines3 = pytest.importorskip("stable_baselines3")
    from rlverify.registry.steps.sac import SAC
    from rlverify.registry.steps.sac_model import AUTOMATIC, FIXED
    from rlverify.testing.adapters import sb3
    from rlverify.testing.update.check import form_of

    auto = sb3.sac(stable_baselines3.SAC("MlpPolicy", "Pendulum-v1", device="cpu"))
    fixed = sb3.sac(stable_baselines3.SAC("MlpPolicy", "Pendulum-v1", ent_coef=0.2, device="cpu"))
    assert form_of(SAC, auto.step) == AUTOMATIC
    assert form_of(SAC, fixed.step) == FIXED
    for adapter in (auto, fixed):
        assert adapter.options["log_det_epsilon"] == 1e-6
        assert adapter.options["conventions"].critic_loss_scale == 0.5
    with pytest.raises(TypeError, match=r"stable_baselines3\.SAC"):
        sb3.sac(stable_baselines3.TD3("MlpPolicy", "Pendulum-v1", device="cpu"))
