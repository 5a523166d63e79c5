"""The scripts in examples/ run as a user runs them, each in its own process, with short options."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = [pytest.mark.slow, pytest.mark.needs_torch]

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = ROOT / "examples"


def run_example(name: str, *options: str) -> str:
    """Run ``python examples/<name> OPTIONS`` from the repository root; its output."""
    environment = {**os.environ, "PYTHONPATH": str(ROOT)}
    done = subprocess.run(
        [sys.executable, str(EXAMPLES / name), *options],
        cwd=ROOT,
        env=environment,
        capture_output=True,
        text=True,
        timeout=180,
        check=False,
    )
    assert done.returncode == 0, f"{name} exited {done.returncode}:\n{done.stdout}\n{done.stderr}"
    return done.stdout


def test_every_example_is_run_here() -> None:
    """A new script in examples/ needs its test below."""
    tested = {"cartpole_loop.py", "check_a_cleanrl_style_step.py", "tiny_sweep.py"}
    assert {path.name for path in EXAMPLES.glob("*.py")} == tested


def test_cartpole_loop() -> None:
    out = run_example("cartpole_loop.py", "--steps", "700")
    assert "episode    1  return" in out
    assert "done: 700 steps" in out


def test_check_a_cleanrl_style_step() -> None:
    out = run_example("check_a_cleanrl_style_step.py")
    correct, _, planted = out.partition("== the same step with a planted bug ==")
    assert "dqn step: agrees with the reference" in correct
    assert "does not match the reference" in planted
    assert "[target_from_online_network]" in planted
    assert "named bugs: target_from_online_network" in planted


def test_tiny_sweep() -> None:
    out = run_example("tiny_sweep.py", "--steps", "300", "--episodes", "2")
    for seed in range(4):
        assert f"seed {seed}: final evaluation" in out
    assert "IQM over 4 seeds:" in out
