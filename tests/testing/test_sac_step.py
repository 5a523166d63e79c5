"""``check_update("sac", step)``: SAC's step-algorithm record (:mod:`rlverify.registry.steps.sac`).

Correct SAC steps in both update orders (Stable-Baselines3's temperature, critics, actor;
CleanRL's critics, actor, temperature) and both temperature forms (automatic, fixed) pass; the
catalogued SAC bugs (:mod:`tests.testing.step_catalogue`) are each named first (the slow test in
``test_check_update.py`` runs every entry; here the classes the issue names are counted); the kit
hands a SAC step what its signature declares.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, cast

import numpy as np
import pytest
import torch
from numpy.testing import assert_allclose

from rlverify.errors import ConfigError
from rlverify.registry.cases import MLPParams
from rlverify.registry.steps.algorithms import step_algorithm
from rlverify.registry.steps.cases import BatchArrays, StepCase
from rlverify.registry.steps.hypotheses import STEP_CONTRACT_BUGS
from rlverify.registry.steps.sac import SAC, SACWiring
from rlverify.registry.steps.sac_model import DELAYED, FIXED, FRESH_NOISE
from rlverify.registry.steps.trajectory import CallRecord
from rlverify.testing import Batch, UpdateMismatch, check_update
from rlverify.testing.update.check import form_of
from tests.testing import correct_steps as cs
from tests.testing import step_catalogue
from tests.testing.step_catalogue import STEP_CATALOGUE

pytestmark = pytest.mark.needs_torch

SAC_CLASSES = {
    "target_uses_online_critics",
    "no_entropy_in_target",
    "actor_on_target_critics",
    "actor_on_one_critic",
    "temperature_on_actor_graph",
    "temperature_loss_sign",
    "no_optimizer_step",  # log_alpha never stepped
    "targets_not_updated",
    "tau_swapped",  # the targets blended with 1 − τ
    "truncation_as_terminal",
    "missing_zero_grad",
    "single_target_critic",
}
"""The step bugs issue 21 names for SAC (its "next action from the target actor" has no target
actor to take in this signature: the catalogue's stand-in is the next action drawn with the
current states' noise)."""


def _adam(parameters: Any) -> torch.optim.Optimizer:
    return torch.optim.Adam(parameters, lr=0.01)


CORRECT: list[tuple[Callable[..., Any], dict[str, Any]]] = [
    (cs.sac_step_sb3, {}),
    (cs.sac_step_sb3, {"optimizer": _adam}),
    (cs.sac_step_cleanrl, {"temperature_loss": "alpha"}),
    (cs.sac_step_cleanrl_fresh_noise, {}),
    (cs.sac_step_cleanrl_delayed, {}),
    (cs.sac_step_cleanrl_delayed, {"optimizer": _adam}),
    (cs.sac_step_fixed_alpha, {}),
    (cs.sac_step_fixed_alpha, {"optimizer": _adam}),
]


@pytest.mark.slow
@pytest.mark.parametrize(
    ("step", "options"),
    CORRECT,
    ids=[f"{s.__name__}-{'-'.join(o) or 'default'}" for s, o in CORRECT],
)
def test_correct_sac_steps_in_both_orders_and_both_temperature_forms_pass(
    step: Callable[..., Any], options: dict[str, Any]
) -> None:
    report = check_update("sac", step, max_examples=40, **options)
    assert report.examples >= 1
    assert report.actor_gradient_at is not None


def test_the_report_says_which_order_the_step_took() -> None:
    sb3 = check_update("sac", cs.sac_step_sb3, max_examples=5)
    cleanrl = check_update("sac", cs.sac_step_cleanrl_fresh_noise, max_examples=5)
    fixed = check_update("sac", cs.sac_step_fixed_alpha, max_examples=5)
    assert sb3.order == "alpha_optimizer, then critic_optimizer, then actor_optimizer"
    assert cleanrl.order == "critic_optimizer, then actor_optimizer, then alpha_optimizer"
    assert fixed.order == "critic_optimizer, then actor_optimizer"
    assert any("log_alpha stepped" in c for c in sb3.checks)


def test_the_sac_catalogue_names_the_issues_classes_and_at_least_12_bugs() -> None:
    sac = [entry for entry in STEP_CATALOGUE if entry.algorithm == "sac"]
    assert {entry.bug for entry in sac} >= SAC_CLASSES, SAC_CLASSES - {e.bug for e in sac}
    assert len({entry.bug for entry in sac}) >= 12
    known = {bug.bug for bug in SAC.bugs} | set(STEP_CONTRACT_BUGS)
    assert {entry.bug for entry in sac} <= known


@pytest.mark.slow
def test_cleanrls_alpha_form_is_named_unless_declared_and_declaring_it_elsewhere_is_refused() -> (
    None
):
    with pytest.raises(UpdateMismatch) as caught:
        check_update("sac", cs.sac_step_cleanrl, max_examples=30, shrink=False)
    assert caught.value.bugs[:1] == ("alpha_form_temperature_loss",)
    with pytest.raises(UpdateMismatch) as declared:
        check_update(
            "sac", cs.sac_step_sb3, max_examples=30, shrink=False, temperature_loss="alpha"
        )
    assert declared.value.bugs[:1] == ("log_alpha_form_temperature_loss",)
    with pytest.raises(ConfigError, match="temperature_loss does not apply to 'td3'"):
        check_update("td3", cs.td3_step, temperature_loss="alpha")
    with pytest.raises(ConfigError, match="'log_alpha' or 'alpha'"):
        check_update("sac", cs.sac_step_sb3, temperature_loss="log")  # type: ignore[arg-type]


def test_the_form_is_read_from_the_signature() -> None:
    assert form_of(SAC, cs.sac_step_sb3) == 0
    assert form_of(SAC, cs.sac_step_fixed_alpha) == FIXED
    assert form_of(SAC, cs.sac_step_cleanrl_fresh_noise) == FRESH_NOISE
    assert form_of(SAC, cs.sac_step_cleanrl_delayed) == DELAYED
    assert form_of(SAC, step_catalogue.sac_delayed_without_delay) == DELAYED
    fixed = SAC.signature(FIXED)
    assert "alpha" in fixed
    assert not {"log_alpha", "alpha_optimizer", "target_entropy"} & set(fixed)
    assert SAC.signature(FRESH_NOISE)[-1] == "temperature_noise"
    assert step_algorithm("sac") is SAC


def test_a_step_that_mixes_the_fixed_and_the_automatic_form_is_a_signature_mismatch() -> None:
    def mixed(batch: Batch, *, alpha: float, log_alpha: torch.Tensor, **k: Any) -> None:
        raise AssertionError("not called")

    with pytest.raises(UpdateMismatch) as caught:
        check_update("sac", mixed)
    assert caught.value.kind == "signature"


def test_the_kit_hands_a_sac_step_its_noises_and_log_alpha_as_a_tensor_its_optimiser_owns() -> None:
    seen: list[dict[str, Any]] = []

    def recording(batch: Batch, **k: Any) -> None:
        seen.append(
            {
                "log_alpha": k["log_alpha"],
                "owned": any(
                    p is k["log_alpha"]
                    for g in k["alpha_optimizer"].param_groups
                    for p in g["params"]
                ),
                "noise": tuple(k["noise"].shape),
                "next_noise": tuple(k["next_noise"].shape),
                "rows": len(batch),
                "keys": set(k),
            }
        )
        cs.sac_step_sb3(batch, **k)

    check_update("sac", recording, max_examples=5)
    assert seen
    for call in seen:
        assert isinstance(call["log_alpha"], torch.Tensor)
        assert call["log_alpha"].dim() == 0
        assert call["log_alpha"].requires_grad
        assert call["owned"]
        assert call["noise"] == call["next_noise"]
        assert call["noise"][0] == call["rows"]
        assert call["keys"] == set(SAC.signature(0))


def _linear(weight: list[list[float]], bias: list[float], **kw: Any) -> MLPParams:
    return MLPParams((np.array(weight),), (np.array(bias),), "tanh", "identity", **kw)


def test_the_prediction_of_the_temperature_gradient_by_hand() -> None:
    """One row, one action, a linear actor with μ = 0 and z = 0: log σ = −2 + 1.25·(tanh 0 + 1)
    = −0.75; with ε = 0, u = 0, a = 0, so log π = log N(0) − log σ − log(1 − 0) = −½ log 2π +
    0.75. With H̄ = −1, the log-α loss's gradient is −(log π + H̄) = ½ log 2π + 0.25; the α form's
    is α times that, α = e^{log α} = e^{0.5}; with the sign flipped, the negative."""
    actor = _linear([[0.0], [0.0]], [0.0, 0.0], log_std_bounds=(-2.0, 0.5))
    batch = BatchArrays(
        observations=np.array([[1.0]]),
        actions=np.array([[0.5]]),
        rewards=np.array([1.0]),
        next_observations=np.array([[2.0]]),
        terminated=np.array([False]),
        truncated=np.array([False]),
    )
    zero = np.zeros((1, 1))
    case = StepCase(
        "sac",
        (batch,),
        {
            n: actor if n == "actor" else _linear([[1.0, 1.0]], [0.0], state_features=1)
            for n in SAC.networks
            if n != "log_alpha"
        },
        0.9,
        0.5,
        noises=(zero,),
        next_noises=(zero,),
        temperature_noises=(zero,),
        scalars={"log_alpha": 0.5},
        alpha=0.2,
        target_entropy=-1.0,
    )
    start = {n: [a.copy() for a in p.parameters()] for n, p in case.networks.items()}
    start["log_alpha"] = [np.asarray(0.5)]
    expected = 0.5 * np.log(2 * np.pi) + 0.25
    for wiring, factor in (
        (SACWiring(), 1.0),
        (SACWiring(temperature_loss="alpha"), np.exp(0.5)),
        (SACWiring(temperature_sign=-1.0), -1.0),
    ):
        prediction = SAC.predict_call(case, 0, CallRecord(start=start), None, wiring)
        for alternative in prediction.gradients["alpha_optimizer"]:
            assert_allclose(alternative.expected[0], factor * expected, rtol=1e-12)


@pytest.mark.slow
def test_the_sac_step_end_to_end_on_a_continuous_scripted_env() -> None:
    """The storage check judges a stored batch by the record's stored case: a right SAC step in
    either form passes, and a step that stores truncation as terminal is named."""
    from rlverify.testing import ScriptedEnv, StorageMismatch, check_storage
    from tests.testing.test_storage import collect

    env = ScriptedEnv(continuous=True)
    batch = collect(env)
    report = check_storage(env, batch, algorithm="sac", step=cs.sac_step_sb3)
    assert report.step is not None
    assert report.step.algorithm == "sac"
    fixed = check_storage(env, batch, algorithm="sac", step=cs.sac_step_fixed_alpha)
    assert fixed.step is not None
    assert "alpha_optimizer" not in fixed.step.order
    with pytest.raises(StorageMismatch) as caught:
        check_storage(
            env, batch, algorithm="sac", step=step_catalogue.sac_done_is_terminated_or_truncated
        )
    assert caught.value.bugs[0] == "truncation_as_terminal"


def _epsilon_squashed_gaussian(
    mean: torch.Tensor, log_std: torch.Tensor, noise: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Stable-Baselines3's and CleanRL's log-density: the Gaussian at u, less log(1 − a² + 1e-6)."""
    u = mean + log_std.exp() * noise
    a = torch.tanh(u)
    normal = torch.distributions.Normal(mean, log_std.exp())
    return a, (normal.log_prob(u) - torch.log(1 - a**2 + 1e-6)).sum(1)


def _sb3_shaped_step(*, epsilon: bool, half: bool) -> Callable[..., None]:
    """Stable-Baselines3's SAC.train written out: its order, its ``+ 1e-6`` in the log-determinant
    (with ``epsilon``) and its ``0.5 · Σ MSE`` critic loss (with ``half``)."""
    sample = _epsilon_squashed_gaussian if epsilon else None

    def step(
        batch: Batch,
        *,
        actor: torch.nn.Module,
        critic_1: torch.nn.Module,
        critic_2: torch.nn.Module,
        critic_1_target: torch.nn.Module,
        critic_2_target: torch.nn.Module,
        log_alpha: torch.Tensor,
        actor_optimizer: torch.optim.Optimizer,
        alpha_optimizer: torch.optim.Optimizer,
        critic_optimizer: torch.optim.Optimizer,
        gamma: float,
        tau: float,
        target_entropy: float,
        noise: torch.Tensor,
        next_noise: torch.Tensor,
    ) -> None:
        from rlverify.torch import squashed_gaussian

        squash = squashed_gaussian if sample is None else sample
        mean, log_std = cast("tuple[torch.Tensor, torch.Tensor]", actor(batch.observations))
        action, log_prob = squash(mean, log_std, noise)
        alpha = torch.exp(log_alpha.detach())
        alpha_loss = -(log_alpha * (log_prob + target_entropy).detach()).mean()
        alpha_optimizer.zero_grad()
        alpha_loss.backward()
        alpha_optimizer.step()
        with torch.no_grad():
            s2 = batch.next_observations
            next_mean, next_log_std = cast("tuple[torch.Tensor, torch.Tensor]", actor(s2))
            next_action, next_log_prob = squash(next_mean, next_log_std, next_noise)
            soft = torch.min(critic_1_target(s2, next_action), critic_2_target(s2, next_action))
            y = batch.rewards + gamma * (~batch.terminated).float() * (
                soft.squeeze(1) - alpha * next_log_prob
            )
        q_1 = critic_1(batch.observations, batch.actions).squeeze(1)
        q_2 = critic_2(batch.observations, batch.actions).squeeze(1)
        critic_loss = (0.5 if half else 1.0) * (
            torch.nn.functional.mse_loss(q_1, y) + torch.nn.functional.mse_loss(q_2, y)
        )
        critic_optimizer.zero_grad()
        critic_loss.backward()
        critic_optimizer.step()
        q = torch.min(critic_1(batch.observations, action), critic_2(batch.observations, action))
        actor_loss = (alpha * log_prob - q.squeeze(1)).mean()
        actor_optimizer.zero_grad()
        actor_loss.backward()
        actor_optimizer.step()
        with torch.no_grad():
            for target, online in ((critic_1_target, critic_1), (critic_2_target, critic_2)):
                for t, p in zip(target.parameters(), online.parameters(), strict=True):
                    t.lerp_(p, tau)

    return step


@pytest.mark.slow
def test_the_epsilon_in_the_log_determinant_is_named_at_step_level_and_declarable() -> None:
    """log(1 − tanh² u + 1e-6) moves every log π by about 1e-6 / (1 − a²): within 64 times the
    rounding tolerance, yet outside it; the kit names it by the formula that fits within the
    tolerance itself, and a step that declares it (log_det_epsilon=1e-6) passes, as does the exact
    form under that declaration (the ε is below its rounding there)."""
    step = _sb3_shaped_step(epsilon=True, half=False)
    with pytest.raises(UpdateMismatch) as caught:
        check_update("sac", step, max_examples=40, shrink=False)
    assert caught.value.bugs[:1] == ("epsilon_in_log_det",), str(caught.value)
    assert "log_det_epsilon=1e-06" in caught.value.diagnosis[0].fix
    check_update("sac", step, max_examples=20, log_det_epsilon=1e-6)
    with pytest.raises(ConfigError, match="log_det_epsilon does not apply to 'td3'"):
        check_update("td3", cs.td3_step, log_det_epsilon=1e-6)
    with pytest.raises(ConfigError, match=r"log_det_epsilon must be a number in \(0, 1\)"):
        check_update("sac", step, log_det_epsilon=0.0)


@pytest.mark.slow
def test_a_halved_critic_loss_is_named_unless_declared_as_a_critic_loss_scale() -> None:
    """Stable-Baselines3's SAC minimises 0.5 · Σ_k MSE(Q_k, y): undeclared, its critic gradient is
    named gradient_halved, with the declaration in the fix; declared, the kit scales the
    reference's critic gradient (and only it) the same way."""
    from rlverify.testing import Conventions, check_equation

    step = _sb3_shaped_step(epsilon=False, half=True)
    with pytest.raises(UpdateMismatch) as caught:
        check_update("sac", step, max_examples=20, shrink=False)
    assert caught.value.bugs[:1] == ("gradient_halved",), str(caught.value)
    assert "Conventions(critic_loss_scale=0.5)" in caught.value.diagnosis[0].fix
    half = Conventions(critic_loss_scale=0.5)
    report = check_update("sac", step, max_examples=20, conventions=half)
    assert "critic loss scaled by 0.5" in report.conventions
    with pytest.raises(UpdateMismatch) as whole:
        check_update("sac", cs.sac_step_sb3, max_examples=20, shrink=False, conventions=half)
    assert whole.value.bugs[:1] == ("gradient_doubled",), str(whole.value)
    assert "drop the declared Conventions(critic_loss_scale=0.5)" in whole.value.diagnosis[0].fix
    with pytest.raises(ConfigError, match="does not apply to 'dqn'"):
        check_update("dqn", cs.dqn_step, conventions=half)
    with pytest.raises(ConfigError, match="critic_loss_scale"):
        check_equation("critic_loss", lambda q_values, target: q_values, conventions=half)
    with pytest.raises(ValueError, match="critic_loss_scale must be a positive number"):
        Conventions(critic_loss_scale=0.0)
