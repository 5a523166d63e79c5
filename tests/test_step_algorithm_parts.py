"""A new update-step algorithm is one record; the kit derives the rest from it.

A :class:`~rlverify.registry.steps.record.StepAlgorithm` names its parts (``PARTS``): the networks,
their targets, the optimiser layouts, the hyperparameter keywords and their values, the wiring
class and its prediction, the bugs, what a check checks, the case strategy and the stored-batch
case. These tests make a fake algorithm out of DQN's parts, take each part away in turn and watch
the record refuse, naming it; then register the complete fake and show that the signature check,
the runner, the judging, the diagnosis and the storage check pick it up without another edit.
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Iterator
from typing import Any

import pytest

from rlverify.registry.steps import dqn
from rlverify.registry.steps.algorithms import STEP_ALGORITHMS, register, step_algorithm
from rlverify.registry.steps.cases import BatchArrays, Shape, StepCase
from rlverify.registry.steps.common import StepBug
from rlverify.registry.steps.record import PARTS, StepAlgorithm, StepForm

pytest.importorskip("torch")

NAME = "fake_dqn"


def _draw(draw: Any, shape: Shape) -> StepCase:
    return dqn.draw_dqn_case(draw, shape, NAME)


def _stored(arrays: BatchArrays) -> StepCase:
    return dqn.stored_dqn_case(arrays, NAME)


def _parts() -> dict[str, Any]:
    """Every part of the fake: DQN's, under another name."""
    return {
        "name": NAME,
        "networks": dqn.DQN.networks,
        "targets": dqn.DQN.targets,
        "forms": dqn.DQN.forms,
        "hyperparameters": dqn.DQN.hyperparameters,
        "keywords": dqn.DQN.keywords,
        "wiring": dqn.DQNWiring,
        "predict_call": dqn.predict_dqn_call,
        "bugs": dqn.DQN.bugs,
        "checks": dqn.DQN.checks,
        "draw_case": _draw,
        "stored_case": _stored,
    }


@pytest.fixture
def fake() -> Iterator[StepAlgorithm]:
    record = register(StepAlgorithm(**_parts()))
    try:
        yield record
    finally:
        del STEP_ALGORITHMS[NAME]


def test_the_parts_are_the_records_fields() -> None:
    """Every part a record can lack is one of its fields, so the list cannot drift from the type."""
    names = {f.name for f in dataclasses.fields(StepAlgorithm)}
    assert set(PARTS) <= names


def test_a_fake_algorithm_with_every_part_is_complete() -> None:
    assert StepAlgorithm(**_parts()).missing() == []


def _broken(part: str) -> Any:
    """What the part is replaced by to take it away."""
    return {
        "networks": (),
        "targets": {},
        "forms": (),
        "hyperparameters": (),
        "keywords": None,
        "wiring": object,
        "predict_call": None,
        "bugs": (),
        "checks": (),
        "draw_case": None,
        "stored_case": None,
    }[part]


@pytest.mark.parametrize("part", PARTS)
def test_a_missing_part_is_named(part: str) -> None:
    """Taking one part away makes the record refuse, naming that part and its number."""
    parts = _parts() | {part: _broken(part)}
    number = PARTS.index(part) + 1
    named = f"part {number} of {len(PARTS)}, {part}, is missing"
    with pytest.raises(ValueError, match=rf"^step algorithm '{NAME}': " + re.escape(named)):
        StepAlgorithm(**parts)


def test_a_bug_that_changes_no_field_of_the_wiring_is_named() -> None:
    stray = StepBug("stray", "changes a field DQN has not", "none", {"twin": "first"})
    with pytest.raises(ValueError, match=r"bugs, is missing: stray changes twin, not in its"):
        StepAlgorithm(**{**_parts(), "bugs": (stray,)})


def test_networks_the_forms_or_targets_name_must_be_the_steps() -> None:
    forms = (StepForm({"optimizer": ("q_net",)}),)
    with pytest.raises(ValueError, match=r"networks, is missing: q_net are not among"):
        StepAlgorithm(**{**_parts(), "forms": forms})


def test_a_second_form_must_say_what_declares_it() -> None:
    forms = (*dqn.DQN.forms, StepForm({"optimizer": ("q_network",)}))
    with pytest.raises(ValueError, match=r"forms, is missing: the first form is the default"):
        StepAlgorithm(**{**_parts(), "forms": forms})


def test_an_unknown_algorithm_is_refused_naming_the_known_ones() -> None:
    from rlverify.errors import ConfigError

    with pytest.raises(ConfigError, match=r"one of dqn, double_dqn, ddpg, td3, sac; got 'nosuch'"):
        step_algorithm("nosuch")


def test_the_kit_derives_the_check_from_the_registered_record(fake: StepAlgorithm) -> None:
    """``check_update`` runs, judges and reports a registered fake with no edit of the kit: its
    signature, its networks and optimiser, its prediction and its "what is checked" text."""
    from rlverify.testing import check_update
    from tests.testing.correct_steps import dqn_step

    report = check_update(NAME, dqn_step, max_examples=5)
    assert report.algorithm == NAME
    assert "the target network left alone" in report.checks
    assert report.order == "optimizer"


@pytest.mark.slow
def test_the_diagnosis_and_the_signature_come_from_the_record(fake: StepAlgorithm) -> None:
    from rlverify.testing import UpdateMismatch, check_update
    from tests.testing.step_catalogue import dqn_done_is_terminated_or_truncated

    with pytest.raises(UpdateMismatch) as caught:
        check_update(NAME, dqn_done_is_terminated_or_truncated, max_examples=30)
    assert caught.value.bugs[0] == "truncation_as_terminal"

    def wrong(batch: Any, *, q_network: Any, optimizer: Any, gamma: float) -> None:
        """Lacks the target network."""

    with pytest.raises(UpdateMismatch) as caught:
        check_update(NAME, wrong, max_examples=5)
    assert caught.value.kind == "signature"
    assert "target_network" in caught.value.problem


def test_the_storage_check_builds_its_case_from_the_record(fake: StepAlgorithm) -> None:
    """``check_storage(..., algorithm=NAME, step=...)`` judges the step on the record's stored
    case, and names the step's bug."""
    from rlverify.testing import ScriptedEnv, StorageMismatch, check_storage
    from tests.testing.correct_steps import dqn_step
    from tests.testing.step_catalogue import dqn_done_is_terminated_or_truncated
    from tests.testing.test_storage import collect

    env = ScriptedEnv()
    good = collect(env)
    report = check_storage(env, good, algorithm=NAME, step=dqn_step)
    assert report.step is not None
    with pytest.raises(StorageMismatch) as caught:
        check_storage(env, good, algorithm=NAME, step=dqn_done_is_terminated_or_truncated)
    assert caught.value.bugs[0] == "truncation_as_terminal"
