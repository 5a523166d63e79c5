"""check_update: whole update steps judged against the reference, wiring bugs caught and named."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

pytest.importorskip("torch")

import torch
import torch.nn.functional as F  # noqa: N812
from torch import nn

import rlverify.testing.update.check as update_check
from rlverify.errors import ConfigError
from rlverify.registry import CONTRACT_BUGS
from rlverify.registry.steps.cases import BatchArrays, StepCase, step_cases
from rlverify.registry.steps.hypotheses import STEP_BUGS, STEP_CONTRACT_BUGS
from rlverify.testing import (
    Batch,
    Conventions,
    UpdateMismatch,
    UpdateReport,
    check_equation,
    check_update,
)
from tests.testing import correct_steps as cs
from tests.testing import step_catalogue
from tests.testing.step_catalogue import STEP_CATALOGUE, StepBug

pytestmark = pytest.mark.needs_torch

FAST_EXAMPLES = 60
"""Examples per check (a check stops at its first counterexample): the bugs are found within the
first 30 examples, most within the first 3."""

THOROUGH = settings.default is not None and settings.default.max_examples >= 200
"""Shrinking is most of the time of a failing check (about ten seconds a bug on this machine) and the
diagnosis does not depend on it: the fast tier shrinks once, in the report test below; the thorough
profile shrinks every catalogued bug."""

ISSUE_CLASSES = {
    "truncation_as_terminal",  # SB3 #284's class
    "target_uses_online_actor",  # TorchRL's DDPGLoss(delay_actor=False)
    "selects_with_target_network",  # Double DQN's argmax with the wrong network
    "missing_zero_grad",
    "another_optimizer",  # an optimiser that steps the target (or anything else) behind the kit
    "soft_update_before_step",
    "actor_target_not_updated",  # the soft update of one target only
    "critic_target_not_updated",
}


TD3_CLASSES = {
    "single_target_critic",  # no minimum over the target critics
    "max_of_target_critics",
    "noise_not_clipped",
    "target_action_not_clipped",  # AgileRL #240
    "no_target_smoothing",
    "policy_delay_ignored",  # the actor updated every call
    "targets_updated_every_call",
    "actor_on_second_critic",
    "actor_on_min_critic",
    "second_critic_not_trained",  # ray #4108
    "truncation_as_terminal",
    "own_target_critic",  # two DDPG critics: each to its own target, no minimum
}


def test_the_td3_catalogue_covers_the_classes_the_issue_and_trackers_name() -> None:
    td3 = {entry.bug for entry in STEP_CATALOGUE if entry.algorithm == "td3"}
    assert td3 >= TD3_CLASSES, TD3_CLASSES - td3


def _function_level_bugs() -> set[str]:
    from rlverify.registry import EQUATIONS

    return set(CONTRACT_BUGS) | {b.bug for eq in EQUATIONS for b in eq.bugs}


def test_the_step_catalogue_names_at_least_15_new_step_bugs_and_the_issues_classes() -> None:
    named = {entry.bug for entry in STEP_CATALOGUE}
    new = named - _function_level_bugs()
    assert len(new) >= 15, sorted(new)
    assert named >= ISSUE_CLASSES
    algorithms = {entry.algorithm for entry in STEP_CATALOGUE}
    assert algorithms == {"dqn", "double_dqn", "ddpg", "td3", "sac"}
    known = {bug.bug for bug in STEP_BUGS} | set(STEP_CONTRACT_BUGS)
    assert named <= known, named - known


LOOK_AGAIN_EXAMPLES = 3
"""Examples of each search after the first bug is absorbed, in the catalogue test: it holds the bug
named first, which the first search decides; the searches after it (twenty passing examples each,
most of a catalogued bug's check) still run, on a few cases, so that absorbing every catalogued bug
is exercised. The thorough profile looks again in full. What the later searches name is held by
tests/testing/test_step_deviations.py."""


@pytest.fixture
def brief_second_looks(monkeypatch: pytest.MonkeyPatch) -> None:
    if not THOROUGH:
        monkeypatch.setattr(
            update_check, "look_again_examples", lambda max_examples: LOOK_AGAIN_EXAMPLES
        )


@pytest.mark.slow
@pytest.mark.parametrize("entry", STEP_CATALOGUE, ids=lambda entry: entry.id)
@pytest.mark.usefixtures("brief_second_looks")
def test_every_catalogued_step_bug_is_caught_and_named_first(entry: StepBug) -> None:
    with pytest.raises(UpdateMismatch) as caught:
        check_update(
            entry.algorithm,
            entry.step,
            max_examples=FAST_EXAMPLES,
            shrink=THOROUGH,
            **dict(entry.options),
        )
    error = caught.value
    assert error.bugs[:1] == (entry.bug,), str(error)
    assert error.seconds_to_counterexample >= 0.0
    assert error.case is not None


def _adam(parameters: Any) -> torch.optim.Optimizer:
    return torch.optim.Adam(parameters, lr=0.01)


SB3_LAYOUT = Conventions(columns=True, flags="float")

CORRECT: list[tuple[str, Callable[..., Any], dict[str, Any]]] = [
    ("dqn", cs.dqn_step, {}),
    ("dqn", cs.dqn_step, {"optimizer": _adam}),
    ("dqn", cs.dqn_step_zero_grad_last, {}),
    ("dqn", cs.sb3_dqn_step, {"loss": "huber", "max_grad_norm": 10.0, "conventions": SB3_LAYOUT}),
    ("double_dqn", cs.double_dqn_step, {}),
    ("ddpg", cs.ddpg_step, {}),
    ("ddpg", cs.ddpg_step, {"optimizer": _adam}),
    ("ddpg", cs.sb3_ddpg_step, {"conventions": SB3_LAYOUT}),
    ("ddpg", cs.ddpg_step_summed_losses, {}),
    ("td3", cs.td3_step, {}),
    ("td3", cs.td3_step, {"optimizer": _adam}),
    ("td3", cs.sb3_td3_step, {"conventions": SB3_LAYOUT}),
    ("td3", cs.td3_step_old_critic, {}),
    ("td3", cs.td3_step_two_optimizers, {}),
    ("td3", cs.td3_step_two_optimizers, {"optimizer": _adam}),
    ("td3", cs.td3_step_two_optimizers_one_backward, {}),
]


@pytest.mark.slow
@pytest.mark.parametrize(
    ("algorithm", "step", "options"),
    CORRECT,
    ids=[f"{a}-{s.__name__}-{'-'.join(o) or 'default'}" for a, s, o in CORRECT],
)
def test_correct_steps_written_several_ways_pass(
    algorithm: str, step: Callable[..., Any], options: dict[str, Any]
) -> None:
    report = check_update(algorithm, step, max_examples=25, **options)
    assert isinstance(report, UpdateReport)
    assert report.examples == 25
    assert "the gradient each optimiser applied" in str(report)


@pytest.mark.slow
def test_the_report_says_at_which_critic_the_actor_gradient_was_taken() -> None:
    after = check_update("ddpg", cs.ddpg_step, max_examples=15)
    summed = check_update("ddpg", cs.ddpg_step_summed_losses, max_examples=15)
    assert after.actor_gradient_at == "the updated critic"
    assert summed.actor_gradient_at == "the old critic"
    assert after.order == "critic_optimizer, then actor_optimizer"
    assert check_update("dqn", cs.dqn_step, max_examples=5).actor_gradient_at is None
    td3 = check_update("td3", cs.td3_step, max_examples=15)
    early = check_update("td3", cs.td3_step_old_critic, max_examples=15)
    assert td3.actor_gradient_at == "the updated critic"
    assert early.actor_gradient_at == "the old critic"
    assert td3.order == "critic_optimizer; or critic_optimizer, then actor_optimizer"


@pytest.mark.slow
def test_a_td3_step_is_called_2_policy_delay_times_with_the_kits_noise_and_update_count() -> None:
    seen: list[tuple[int, int, int, float, tuple[int, ...]]] = []

    def recording(batch: Batch, **k: Any) -> None:
        seen.append(
            (
                k["n_updates"],
                k["policy_delay"],
                len(batch),
                k["noise_clip"],
                tuple(k["noise"].shape),
            )
        )
        cs.td3_step(batch, **k)

    check_update("td3", recording, max_examples=12)
    runs: list[list[tuple[int, int, int, float, tuple[int, ...]]]] = []
    for call in seen:
        if call[0] == 1:
            runs.append([])
        runs[-1].append(call)
    assert {run[0][1] for run in runs} == {1, 2, 3}
    for run in runs:
        delay, rows = run[0][1], run[0][2]
        assert [c[0] for c in run] == list(range(1, 2 * delay + 1))
        assert all(c[1] == delay and c[4][0] == rows and 0 < c[3] <= 1 for c in run)


@pytest.mark.slow
def test_a_td3_step_whose_actor_steps_on_the_wrong_calls_is_named_by_the_delay() -> None:
    with pytest.raises(UpdateMismatch) as caught:
        check_update("td3", step_catalogue.td3_delay_counted_from_zero, max_examples=20)
    error = caught.value
    assert error.kind == "structure"
    assert error.bugs == ("policy_delay_miscounted",)
    assert "expected at" in error.diagnosis[0].evidence
    assert "noise of call 1 (n_updates = 1)" in str(error)


@pytest.mark.slow
def test_a_td3_step_with_one_optimiser_per_critic_is_read_from_its_signature() -> None:
    from rlverify.testing.update.check import critic_optimizers

    assert critic_optimizers("td3", cs.td3_step_two_optimizers) == 2
    assert critic_optimizers("td3", step_catalogue.td3_two_forgets_critic_2_target) == 2
    assert critic_optimizers("td3", cs.td3_step) == 1
    assert critic_optimizers("td3", step_catalogue.td3_without_delay) == 1  # **k: the one form
    assert critic_optimizers("ddpg", step_catalogue.td3_two_forgets_critic_2_target) == 1
    report = check_update("td3", cs.td3_step_two_optimizers, max_examples=15)
    assert report.order.endswith(
        "critic_1_optimizer, then critic_2_optimizer, then actor_optimizer"
    )
    assert "critic_1_optimizer and critic_2_optimizer each stepped once per call" in str(report)
    assert report.actor_gradient_at == "the updated critic"


def _half_split(
    batch: Batch,
    *,
    critic_optimizer: torch.optim.Optimizer,
    critic_1_optimizer: torch.optim.Optimizer,
    **k: Any,
) -> None:
    raise AssertionError("never called")


def test_a_td3_step_that_mixes_the_two_forms_is_a_signature_mismatch() -> None:
    with pytest.raises(UpdateMismatch) as caught:
        check_update("td3", _half_split)
    error = caught.value
    assert error.kind == "signature" and error.examples == 0
    assert "critic_1_optimizer, critic_2_optimizer" in str(error)
    assert "critic_optimizer" in error.diagnosis[0].evidence


@pytest.mark.slow
def test_a_td3_step_with_two_critic_optimisers_whose_second_never_steps_is_named() -> None:
    with pytest.raises(UpdateMismatch) as caught:
        check_update("td3", step_catalogue.td3_two_forgets_critic_2_step, max_examples=10)
    error = caught.value
    assert error.kind == "structure"
    assert "critic_2_optimizer.step() was never called" in error.problem


def test_a_ddpg_step_checked_as_td3_is_a_signature_mismatch() -> None:
    with pytest.raises(UpdateMismatch) as caught:
        check_update("td3", cs.ddpg_step)
    assert caught.value.kind == "signature"
    text = str(caught.value)
    assert "critic_1, critic_2" in text and "noise, noise_clip, policy_delay, n_updates" in text


def test_a_target_computed_with_gradient_from_an_unowned_network_is_a_warning_not_a_failure() -> (
    None
):
    quiet = check_update("dqn", cs.dqn_step, max_examples=10)
    warned = check_update("dqn", cs.dqn_step_zero_grad_last, max_examples=10)
    assert quiet.warnings == ()
    assert len(warned.warnings) == 1
    assert "target_network's parameters hold a .grad" in warned.warnings[0]


@pytest.mark.slow
def test_a_mismatch_reports_the_minimal_case_and_expected_against_got_per_parameter() -> None:
    entry = next(e for e in STEP_CATALOGUE if e.bug == "truncation_as_terminal")
    with pytest.raises(UpdateMismatch) as caught:
        check_update(entry.algorithm, entry.step, max_examples=FAST_EXAMPLES)
    error = caught.value
    assert isinstance(error, AssertionError)
    assert error.kind == "value"
    text = str(error)
    assert "Minimal failing case:" in text
    assert "Expected against got:" in text
    assert "q_network." in text and "expected [" in text and "got      [" in text
    assert "[truncation_as_terminal]" in text and "fix:" in text
    # The minimal case keeps a row cut by the time limit: that is where the bug shows.
    assert error.case is not None
    assert any((b.truncated & ~b.terminated).any() for b in error.case.batches)


def _positional_step(
    batch: Batch, net: nn.Module, target_net: nn.Module, optim: torch.optim.Optimizer, gamma: float
) -> None:
    cs.dqn_step(batch, q_network=net, target_network=target_net, optimizer=optim, gamma=gamma)


def test_a_step_with_another_signature_is_reported_as_such_with_an_adapter_before_any_example() -> (
    None
):
    with pytest.raises(UpdateMismatch) as caught:
        check_update("dqn", _positional_step)
    error = caught.value
    assert error.kind == "signature"
    assert error.examples == 0
    assert error.bugs == ("signature",)
    text = str(error)
    assert "your function takes (batch, net, target_net, optim, gamma)" in text
    assert "(batch, *, q_network, target_network, optimizer, gamma)" in text
    assert "return _positional_step(batch, q_network, target_network, optimizer, gamma)" in text


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"algorithm": "td4"}, "algorithm must be one of"),
        ({"loss": "l1"}, "loss must be 'mse' or 'huber'"),
        ({"max_grad_norm": 0.0}, "max_grad_norm must be positive"),
        ({"max_examples": 0}, "max_examples must be at least 1"),
        ({"step": 3}, "step must be callable"),
    ],
)
def test_bad_options_are_named(options: dict[str, Any], message: str) -> None:
    arguments: dict[str, Any] = {"algorithm": "dqn", "step": cs.dqn_step} | options
    with pytest.raises(ConfigError, match=message):
        check_update(arguments.pop("algorithm"), arguments.pop("step"), **arguments)


def _arrays() -> BatchArrays:
    return BatchArrays(
        observations=np.array([[0.5], [1.0], [-1.0]]),
        actions=np.array([0, 1, 1]),
        rewards=np.array([1.0, 2.0, 3.0]),
        next_observations=np.array([[0.0], [0.25], [2.0]]),
        terminated=np.array([True, False, True]),
        truncated=np.array([False, True, True]),
    )


def test_conventions_give_the_batch_in_the_layout_asked_for() -> None:
    plain = Conventions().batch(_arrays())
    assert plain.rewards.shape == (3,) and plain.terminated.dtype == torch.bool
    assert plain.actions.dtype == torch.int64 and plain.observations.dtype == torch.float32
    sb3 = Conventions(columns=True, flags="float").batch(_arrays())
    assert sb3.rewards.shape == sb3.terminated.shape == sb3.actions.shape == (3, 1)
    assert sb3.terminated.dtype == torch.float32
    assert sb3.terminated[:, 0].tolist() == [1.0, 0.0, 1.0]
    mask = Conventions(flags="int", done_mask=True).batch(_arrays())
    assert mask.terminated.tolist() == [0, 1, 0]
    assert mask.truncated.tolist() == [0, 1, 1]
    assert len(plain) == 3
    with pytest.raises(ValueError, match="flags must be"):
        Conventions(flags="double")  # type: ignore[arg-type]


def test_a_step_written_for_columns_fails_in_rlverifys_layout_and_passes_when_declared() -> None:
    with pytest.raises(UpdateMismatch):
        check_update("dqn", cs.sb3_dqn_step, max_examples=10, loss="huber", max_grad_norm=10.0)
    check_update(
        "dqn",
        cs.sb3_dqn_step,
        max_examples=10,
        loss="huber",
        max_grad_norm=10.0,
        conventions=SB3_LAYOUT,
    )


def _done_mask_step(
    batch: Batch,
    *,
    q_network: nn.Module,
    target_network: nn.Module,
    optimizer: torch.optim.Optimizer,
    gamma: float,
) -> None:
    with torch.no_grad():  # batch.terminated holds the done mask 1 - d
        y = (
            batch.rewards
            + gamma * batch.terminated * target_network(batch.next_observations).max(1)[0]
        )
    q = q_network(batch.observations).gather(1, batch.actions[:, None]).squeeze(1)
    optimizer.zero_grad()
    F.mse_loss(q, y).backward()
    optimizer.step()


@pytest.mark.slow
def test_a_done_mask_step_passes_when_declared_and_is_an_inverted_mask_otherwise() -> None:
    check_update(
        "dqn",
        _done_mask_step,
        max_examples=15,
        conventions=Conventions(flags="float", done_mask=True),
    )
    with pytest.raises(UpdateMismatch) as caught:
        check_update(
            "dqn", _done_mask_step, max_examples=15, conventions=Conventions(flags="float")
        )
    assert caught.value.bugs[:1] == ("inverted_terminal_mask",)


PAIRS = {
    "dqn": [("q_network", "target_network")],
    "double_dqn": [("q_network", "target_network")],
    "ddpg": [("actor", "actor_target"), ("critic", "critic_target")],
    "td3": [
        ("actor", "actor_target"),
        ("critic_1", "critic_1_target"),
        ("critic_2", "critic_2_target"),
        ("critic_1", "critic_2"),
    ],
}


@settings(max_examples=40)
@given(st.sampled_from(["dqn", "double_dqn", "ddpg", "td3"]), st.data())
def test_step_cases_give_distinct_online_and_target_weights(
    algorithm: str, data: st.DataObject
) -> None:
    case: StepCase = data.draw(step_cases(algorithm))
    for online, target in PAIRS[algorithm]:
        a, b = case.networks[online], case.networks[target]
        assert [w.shape for w in a.weights] == [w.shape for w in b.weights]
        assert any(not np.array_equal(x, y) for x, y in zip(a.parameters(), b.parameters()))
    assert (case.tau is None) == (algorithm not in ("ddpg", "td3"))
    if algorithm != "td3":
        assert len(case.batches) == 2 and case.noises is None
        return
    assert case.policy_delay in (1, 2, 3) and case.noise_clip is not None
    assert case.noises is not None
    assert len(case.batches) == len(case.noises) == 2 * case.policy_delay
    for batch, noise in zip(case.batches, case.noises, strict=True):
        assert noise.shape == np.asarray(batch.actions).shape
        assert np.array_equal(noise.astype(np.float32), noise)


def test_td3_cases_draw_noise_beyond_its_bound_and_smoothed_actions_beyond_the_action_bounds() -> (
    None
):
    clipped = beyond = 0

    @settings(max_examples=30, database=None)
    @given(step_cases("td3"))
    def collect(case: StepCase) -> None:
        nonlocal clipped, beyond
        assert case.noises is not None and case.noise_clip is not None
        actor = case.networks["actor_target"].numpy_network()
        for batch, noise in zip(case.batches, case.noises, strict=True):
            clipped += int(np.any(np.abs(noise) > case.noise_clip))
            smoothed = actor.forward(batch.next_observations) + np.clip(
                noise, -case.noise_clip, case.noise_clip
            )
            beyond += int(np.any(np.abs(smoothed) > 1))

    collect()
    assert clipped > 10 and beyond > 10


def test_step_cases_draw_every_combination_of_the_two_flags() -> None:
    seen: set[tuple[bool, bool]] = set()

    @settings(max_examples=30, database=None)
    @given(step_cases("dqn"))
    def collect(case: StepCase) -> None:
        for batch in case.batches:
            seen.update(zip(batch.terminated.tolist(), batch.truncated.tolist()))

    collect()
    assert seen == {(False, False), (True, False), (False, True), (True, True)}


def test_check_equation_is_still_exported_beside_check_update() -> None:
    assert callable(check_equation)
