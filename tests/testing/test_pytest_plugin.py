"""rlverify's pytest plugin (``rlverify.pytest_plugin``) and how a check's failure reads in pytest.

Each test runs a user's test file in an inner pytest (``pytester``) and reads its report: a failing
check must read as a failed assertion with the kit's report, and never show the kit's own source
or locals. The inner run loads the plugin with ``-p``, which is what the ``pytest11`` entry point
does in an installed rlverify.
"""

from __future__ import annotations

import subprocess
import sys
from importlib.metadata import entry_points
from pathlib import Path

import pytest

pytest_plugins = ["pytester"]
pytestmark = pytest.mark.needs_torch

ROOT = Path(__file__).resolve().parents[2]
PLUGIN = "rlverify.pytest_plugin"

# Lines of the kit's source that pytest prints when it shows the kit's frames.
KIT_SOURCE = ("def check_equation", "_check(", "def check_update", "raise mismatch", "def _check")

BUGGY_TARGET = """
import torch


def td_target(reward, next_q_values, terminated, *, gamma):
    # the bug: no (1 - terminated), so terminal transitions bootstrap
    return reward + gamma * next_q_values.max(dim=1).values
"""

GOOD_TARGET = """
import torch


def td_target(reward, next_q_values, terminated, *, gamma):
    with torch.no_grad():
        best = next_q_values.max(dim=1).values
        return reward + gamma * torch.where(terminated, 0.0, best)
"""

STEPS = """
import torch
from torch.nn.functional import mse_loss


def dqn_step(batch, *, q_network, target_network, optimizer, gamma, online_target=False):
    source = q_network if online_target else target_network
    with torch.no_grad():
        best = source(batch.next_observations).max(dim=1).values
        y = batch.rewards + gamma * best * (1 - batch.terminated.float())
    q = q_network(batch.observations).gather(1, batch.actions[:, None]).squeeze(1)
    loss = mse_loss(q, y)
    optimizer.zero_grad()
    loss.backward()
    optimizer.step()


def good_step(batch, *, q_network, target_network, optimizer, gamma):
    dqn_step(batch, q_network=q_network, target_network=target_network, optimizer=optimizer, gamma=gamma)


def buggy_step(batch, *, q_network, target_network, optimizer, gamma):
    dqn_step(
        batch, q_network=q_network, target_network=target_network, optimizer=optimizer,
        gamma=gamma, online_target=True,
    )
"""


@pytest.fixture(scope="module", autouse=True)
def _kit_loaded() -> None:
    """Run each check once in this process first. An inline inner run takes back every module it
    imported when it ends; torch's lazily imported parts register native operators once per
    process and fail when imported a second time, so they must be loaded out here."""
    from rlverify.testing import check_equation, check_update
    from rlverify.torch import dqn_td_target

    check_equation("dqn_td_target", dqn_td_target, max_examples=1)
    namespace: dict[str, object] = {}
    exec(STEPS, namespace)
    check_update("dqn", namespace["good_step"], max_examples=1)  # type: ignore[arg-type]


def _plugin_installed() -> bool:
    return any(ep.value == PLUGIN for ep in entry_points(group="pytest11"))


def run_inner(pytester: pytest.Pytester, *args: str) -> pytest.RunResult:
    """The inner pytest, with the plugin loaded as an installed rlverify loads it."""
    # Where the entry point is installed, the inner run loads it by itself, and a second
    # registration of the same module under another name would be refused.
    plugin = [] if _plugin_installed() else ["-p", PLUGIN]
    return pytester.runpytest(*plugin, "-p", "no:cacheprovider", *args)


def assert_no_kit_frames(output: str) -> None:
    for line in KIT_SOURCE:
        assert line not in output, f"the kit's source {line!r} is in the report:\n{output}"
    assert "rlverify/testing/" not in output, output


def test_a_plain_check_equation_shows_the_report_and_no_kit_frames(
    pytester: pytest.Pytester,
) -> None:
    """Without the fixture: ``check_equation`` called in a test fails it with the mismatch, and
    pytest hides the kit's frames (``__tracebackhide__``), so the report is not buried under the
    kit's source and locals."""
    pytester.makepyfile(mine=BUGGY_TARGET)
    pytester.makepyfile(
        test_user="""
        from mine import td_target
        from rlverify.testing import check_equation


        def test_target():
            check_equation("dqn_td_target", td_target, max_examples=30)
        """
    )
    result = run_inner(pytester)
    result.assert_outcomes(failed=1)
    output = result.stdout.str()
    assert "EquationMismatch" in output
    assert "dqn_td_target" in output
    assert "[no_terminal_mask]" in output
    assert 'check_equation("dqn_td_target", td_target' in output  # the user's own line stays
    assert_no_kit_frames(output)


def test_the_fixture_fails_a_test_with_the_report_alone(pytester: pytest.Pytester) -> None:
    pytester.makepyfile(mine=BUGGY_TARGET)
    pytester.makepyfile(
        test_user="""
        from mine import td_target


        def test_target(rlverify_check):
            rlverify_check.equation("dqn_td_target", td_target, max_examples=30)
        """
    )
    result = run_inner(pytester)
    result.assert_outcomes(failed=1)
    output = result.stdout.str()
    assert "dqn_td_target" in output
    assert "[no_terminal_mask]" in output
    assert "During handling" not in output
    assert_no_kit_frames(output)


def test_the_fixture_passes_a_right_function_and_returns_the_report(
    pytester: pytest.Pytester,
) -> None:
    pytester.makepyfile(mine=GOOD_TARGET)
    pytester.makepyfile(
        test_user="""
        from mine import td_target


        def test_target(rlverify_check):
            report = rlverify_check.equation("dqn_td_target", td_target, max_examples=20)
            assert report.equation == "dqn_td_target"
        """
    )
    run_inner(pytester).assert_outcomes(passed=1)


def test_the_fixture_checks_whole_steps(pytester: pytest.Pytester) -> None:
    """``.update``: a right step passes and returns the report; a step that bootstraps from the
    online network fails with the named bug, and no kit frame."""
    pytester.makepyfile(steps=STEPS)
    pytester.makepyfile(
        test_user="""
        from steps import buggy_step, good_step


        def test_good(rlverify_check):
            report = rlverify_check.update("dqn", good_step, max_examples=10)
            assert report.algorithm == "dqn"


        def test_buggy(rlverify_check):
            rlverify_check.update("dqn", buggy_step, max_examples=10)
        """
    )
    result = run_inner(pytester)
    result.assert_outcomes(passed=1, failed=1)
    output = result.stdout.str()
    assert "[target_from_online_network]" in output
    assert_no_kit_frames(output)


def test_a_plain_check_update_shows_the_report_and_no_kit_frames(
    pytester: pytest.Pytester,
) -> None:
    pytester.makepyfile(steps=STEPS)
    pytester.makepyfile(
        test_user="""
        from rlverify.testing import check_update
        from steps import buggy_step


        def test_buggy():
            check_update("dqn", buggy_step, max_examples=10)
        """
    )
    result = run_inner(pytester)
    result.assert_outcomes(failed=1)
    output = result.stdout.str()
    assert "UpdateMismatch" in output
    assert "[target_from_online_network]" in output
    assert_no_kit_frames(output)


def test_the_entry_point_is_declared() -> None:
    """pyproject.toml declares the plugin under ``pytest11``, the group pytest loads at start."""
    tomllib = pytest.importorskip("tomllib")  # Python >= 3.11
    with (ROOT / "pyproject.toml").open("rb") as file:
        project = tomllib.load(file)["project"]
    assert project["entry-points"]["pytest11"] == {"rlverify": PLUGIN}


def test_loading_the_plugin_imports_neither_torch_nor_hypothesis() -> None:
    """pytest imports every installed plugin at start: a session that never uses the fixture
    must not pay for torch, Hypothesis or the kit."""
    code = (
        f"import sys, {PLUGIN}; "
        "print(sorted(m for m in ('torch', 'hypothesis', 'rlverify.testing') if m in sys.modules))"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT
    )
    assert done.stdout.strip() == "[]"
