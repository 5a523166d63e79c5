"""docs/verify-your-update.md shows what the kit does: its worked example's step is caught and named
as the page says, its one-line fix passes, and every step bug the page names is one the kit knows."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import pytest

pytest.importorskip("torch")

from rlverify.registry.steps.hypotheses import STEP_BUGS, STEP_CONTRACT_BUGS

PAGE = Path(__file__).resolve().parents[2] / "docs" / "verify-your-update.md"

pytestmark = pytest.mark.needs_torch


def _blocks() -> list[str]:
    blocks: list[str] = re.findall(r"^```python\n(.*?)^```$", PAGE.read_text("utf-8"), re.M | re.S)
    return blocks


def _block_ending(line: str) -> str:
    """The page's one Python block whose last line is ``line``."""
    found = [code for code in _blocks() if code.rstrip().endswith(line)]
    assert len(found) == 1, f"{len(found)} blocks end with {line!r}"
    return found[0]


def _example() -> str:
    return _block_ending('check_update("dqn", my_update)')


def _step(code: str) -> Any:
    namespace: dict[str, Any] = {}
    exec(code.replace('check_update("dqn", my_update)', ""), namespace)
    return namespace["my_update"], namespace["check_update"]


@pytest.mark.slow
def test_the_worked_example_is_named_as_the_page_shows() -> None:
    from rlverify.testing import UpdateMismatch

    step, check_update = _step(_example())
    with pytest.raises(UpdateMismatch) as caught:
        check_update("dqn", step, max_examples=60)
    assert caught.value.bugs[0] == "truncation_as_terminal"
    report = str(caught.value)
    text = PAGE.read_text("utf-8")
    for line in (
        "Minimal failing case:",
        "truncated         = [ True]",
        "[truncation_as_terminal]",
    ):
        assert line in report
        assert line in text


def test_the_fix_the_page_gives_passes() -> None:
    code = _example()
    bug = "dones = (batch.terminated | batch.truncated).float()"
    fix = "dones = batch.terminated.float()"
    assert f"`{fix}`" in PAGE.read_text("utf-8")
    step, check_update = _step(code.replace(bug, fix))
    check_update("dqn", step, max_examples=30)


def test_every_step_bug_the_page_names_is_known() -> None:
    text = PAGE.read_text("utf-8").split("## What the kit can name", 1)[1]
    named = set(re.findall(r"`([a-z_]+)`", text))
    known = {bug.bug for bug in STEP_BUGS} | set(STEP_CONTRACT_BUGS)
    assert len(named) >= 20
    assert named <= known, named - known


@pytest.mark.slow
def test_the_td3_step_the_page_shows_passes_and_its_bugs_are_known() -> None:
    code = _block_ending('check_update("td3", td3_update)')
    namespace: dict[str, Any] = {}
    exec(code.replace('check_update("td3", td3_update)', ""), namespace)
    report = namespace["check_update"]("td3", namespace["td3_update"], max_examples=30)
    assert report.actor_gradient_at == "the updated critic"
    section = PAGE.read_text("utf-8").split("## TD3", 1)[1].split("\n## ", 1)[0]
    names = section.split("The TD3 bugs it names:", 1)[1]
    named = set(re.findall(r"`([a-z_0-9]+)`", names))
    known = {bug.bug for bug in STEP_BUGS} | set(STEP_CONTRACT_BUGS)
    assert len(named) >= 15
    assert named <= known, named - known


def _sac_section() -> str:
    return PAGE.read_text("utf-8").split("## SAC", 1)[1].split("\n## ", 1)[0]


@pytest.mark.slow
def test_the_sac_step_the_page_shows_passes_and_its_bug_is_named_as_shown() -> None:
    from rlverify.testing import UpdateMismatch

    code = _block_ending('check_update("sac", sac_update)')
    namespace: dict[str, Any] = {}
    exec(code.replace('check_update("sac", sac_update)', ""), namespace)
    namespace["check_update"]("sac", namespace["sac_update"], max_examples=30)

    correct = "y = batch.rewards + gamma * (~batch.terminated) * (next_q - alpha * next_log_prob)"
    planted = "y = batch.rewards + gamma * (~batch.terminated) * next_q"
    assert correct in code
    assert f"`{planted}`" in " ".join(_sac_section().split())
    exec(code.replace(correct, planted).replace('check_update("sac", sac_update)', ""), namespace)
    with pytest.raises(UpdateMismatch) as caught:
        namespace["check_update"]("sac", namespace["sac_update"], max_examples=60)
    assert caught.value.bugs[0] == "no_entropy_in_target"
    report = str(caught.value)
    for line in (
        "in call 1, the gradient critic_optimizer applied to critic_1 and critic_2 is not the "
        "reference loss's gradient",
        "[no_entropy_in_target] leaves the entropy term out of the target",
    ):
        assert line in report
        assert line in _sac_section()


def test_every_sac_bug_the_page_names_is_known() -> None:
    names = _sac_section().split("The SAC bugs it names:", 1)[1]
    named = set(re.findall(r"`([a-z_0-9]+)`", names))
    known = {bug.bug for bug in STEP_BUGS} | set(STEP_CONTRACT_BUGS)
    assert len(named) >= 15
    assert named <= known, named - known
