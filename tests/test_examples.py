"""The scripts in examples/ run as a user runs them, each in its own process, with short options."""

from __future__ import annotations

import importlib.util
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


@pytest.mark.parametrize(
    "values", [[3.0], [1.0, 2.0, 9.0], [1.0, 2.0, 3.0, 100.0], list(range(10))]
)
def test_the_tiny_sweeps_iqm_is_the_reports(values: list[float]) -> None:
    """tiny_sweep.py computes the IQM by hand (scipy is not in the train extra); it must be the
    one `rlverify report` gives, ``scipy.stats.trim_mean(x, 0.25)``."""
    pytest.importorskip("scipy")
    from rlverify.sweep.stats import iqm

    spec = importlib.util.spec_from_file_location("tiny_sweep", EXAMPLES / "tiny_sweep.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    assert module.interquartile_mean(values) == pytest.approx(iqm(values), rel=1e-12)
