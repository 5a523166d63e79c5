"""The same check of the same code gives the same report, whatever the process imported before.

Hypothesis draws a few values from the literals of every local module already imported; the kit's
searches switch that pool off (``rlverify.testing._core.without_local_constants``). Each test runs
one check in a fresh interpreter, once alone and once after importing modules full of unrelated
literals (the agents' presets and a module written for the test), and compares the reports word for
word, only the seconds it took masked.
"""

from __future__ import annotations

import re
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

pytest.importorskip("torch")

# Each case runs the kit in fresh child processes (nox -s slow).
pytestmark = [pytest.mark.needs_torch, pytest.mark.slow]

ROOT = Path(__file__).resolve().parents[2]

# A module of literals of every kind Hypothesis collects; imported before the check in one run.
LITERALS = "\n".join(
    [f"INTS_{i} = ({i * 37 + 1}, -{i * 11 + 3}, {2**i + 5})" for i in range(40)]
    + [
        f"FLOATS_{i} = ({i / 7 + 0.013:.6f}, -{i * 1.37 + 0.5:.4f}, 1e-{i % 9 + 1})"
        for i in range(40)
    ]
)

STEP_CHECK = """
from tests.docs.test_update_page import _example, _step
from rlverify.testing import UpdateMismatch
step, check_update = _step(_example())
try:
    check_update("dqn", step, max_examples=60)
except UpdateMismatch as error:
    print(error)
"""

EQUATION_CHECK = """
import torch
from rlverify.testing import EquationMismatch, check_equation

def td_target(reward, next_q_values, terminated, *, gamma):
    # the classic slip: max over the batch axis instead of the action axis
    return reward + gamma * (1 - terminated.float()) * next_q_values.max(dim=0).values.mean()

try:
    check_equation("dqn_td_target", td_target)
except EquationMismatch as error:
    print(error)
"""


def _report(tmp_path: Path, check: str, *, imports_first: bool) -> str:
    (tmp_path / "many_literals.py").write_text(LITERALS + "\n")
    prelude = "import rlverify.agents, many_literals\n" if imports_first else ""
    code = prelude + textwrap.dedent(check)
    env = {"PYTHONPATH": f"{ROOT}{':' + str(tmp_path)}", "PATH": "/usr/bin:/bin"}
    done = subprocess.run(
        [sys.executable, "-c", code],
        cwd=tmp_path,
        env={**env, "HYPOTHESIS_PROFILE": "ci"},
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip(), "the check found nothing to report"
    return re.sub(r"\d+\.\d+ s\b", "<seconds> s", done.stdout)


@pytest.mark.parametrize(
    "check", [STEP_CHECK, EQUATION_CHECK], ids=["check_update", "check_equation"]
)
def test_a_report_does_not_depend_on_what_was_imported_before(tmp_path: Path, check: str) -> None:
    alone = _report(tmp_path, check, imports_first=False)
    after = _report(tmp_path, check, imports_first=True)
    assert after == alone
