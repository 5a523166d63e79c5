"""``rlverify check MODULE:ATTR --equation NAME``: a readable report, exit 0 or 1, one-line errors."""

from __future__ import annotations

import sys
import textwrap
from pathlib import Path

import pytest

pytest.importorskip("torch")

from rlverify.cli import main
from rlverify.errors import ConfigError
from rlverify.testing.commands import check_command, load_target

# Each case runs `rlverify check` in a child process (nox -s slow).
pytestmark = [pytest.mark.needs_torch, pytest.mark.slow]

BUGGY = textwrap.dedent(
    """
    import torch


    def td_target(reward, next_q_values, terminated, *, gamma):
        with torch.no_grad():
            return reward + gamma * next_q_values.max(dim=1).values


    def correct(reward, next_q_values, terminated, *, gamma):
        with torch.no_grad():
            return reward + gamma * (~terminated) * next_q_values.max(dim=1).values


    class Agent:
        @staticmethod
        def target(reward, next_q_values, terminated, *, gamma):
            return correct(reward, next_q_values, terminated, gamma=gamma)


    NOT_A_FUNCTION = 3
    """
)


@pytest.fixture
def my_dqn(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    path = tmp_path / "my_dqn_for_check.py"
    path.write_text(BUGGY)
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "path", list(sys.path))
    monkeypatch.delitem(sys.modules, "my_dqn_for_check", raising=False)
    return path


def test_a_buggy_file_fails_with_a_report(my_dqn: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["check", f"{my_dqn}:td_target", "--equation", "dqn_td_target", "--examples", "50"])
    out = capsys.readouterr().out
    assert code == 1
    assert "dqn_td_target (torch, float32) does not match the reference" in out
    assert "Minimal failing input" in out
    assert "[no_terminal_mask] bootstraps through terminal states" in out
    assert out.rstrip().endswith("FAIL")


def test_a_correct_dotted_module_passes(my_dqn: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code = check_command(
        "my_dqn_for_check:correct", equation="dqn_td_target", backend="torch", examples=20
    )
    out = capsys.readouterr().out
    assert code == 0
    assert "agrees with the reference on 40 examples" in out
    assert out.rstrip().endswith("PASS")


def test_a_relative_file_path_and_a_nested_attribute(
    my_dqn: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code = check_command(
        "my_dqn_for_check.py:Agent.target", equation="dqn_td_target", backend="torch", examples=10
    )
    assert code == 0


def test_the_numpy_backend(capsys: pytest.CaptureFixture[str]) -> None:
    code = check_command(
        "rlverify.reference:soft_update", equation="soft_update", backend="numpy", examples=10
    )
    assert code == 0
    assert "soft_update (numpy, float64)" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("target", "message"),
    [
        ("my_dqn_for_check.py", "expected MODULE:ATTR"),
        ("missing_module_xyz:f", "no module named 'missing_module_xyz'"),
        ("missing_file.py:f", "no such file: missing_file.py"),
        ("my_dqn_for_check.py:nope", "has no attribute 'nope'; its functions: Agent, correct"),
        ("my_dqn_for_check.py:NOT_A_FUNCTION", "is a int, not a function"),
    ],
)
def test_a_bad_target_is_a_config_error(my_dqn: Path, target: str, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        load_target(target)


def test_a_file_that_fails_to_import_is_a_config_error(tmp_path: Path) -> None:
    broken = tmp_path / "broken.py"
    broken.write_text("raise RuntimeError('oops')\n")
    with pytest.raises(ConfigError, match=r"importing .*broken\.py failed: RuntimeError: oops"):
        load_target(f"{broken}:f")


def test_errors_print_one_line_and_exit_2(my_dqn: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["check", f"{my_dqn}:td_target", "--equation", "dqn_target"])
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1
    assert err.startswith("rlverify check: error: no equation named 'dqn_target'")


STEPS = textwrap.dedent(
    """
    import torch
    import torch.nn.functional as F


    def _gradient_step(batch, q_network, evaluator, optimizer, gamma):
        with torch.no_grad():
            next_q = evaluator(batch.next_observations).max(dim=1).values
            y = batch.rewards + gamma * (~batch.terminated) * next_q
        q = q_network(batch.observations).gather(1, batch.actions[:, None]).squeeze(1)
        optimizer.zero_grad()
        F.mse_loss(q, y).backward()
        optimizer.step()


    def online_target(batch, *, q_network, target_network, optimizer, gamma):
        _gradient_step(batch, q_network, q_network, optimizer, gamma)


    def soft_updating(batch, *, q_network, target_network, optimizer, gamma):
        _gradient_step(batch, q_network, target_network, optimizer, gamma)
        with torch.no_grad():
            for t, o in zip(target_network.parameters(), q_network.parameters()):
                t.lerp_(o, 0.01)
    """
)


@pytest.fixture
def my_steps(tmp_path: Path) -> Path:
    path = tmp_path / "my_steps_for_check.py"
    path.write_text(STEPS)
    return path


def test_update_checks_a_whole_step_and_names_its_bug(
    my_steps: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """``rlverify check FILE:FUNC --update dqn``: check_update in the same isolated child as
    ``--equation``, the same report and exit codes."""
    code = main(["check", f"{my_steps}:online_target", "--update", "dqn", "--examples", "30"])
    out = capsys.readouterr().out
    assert code == 1
    assert out.startswith(f"Checking {my_steps}:online_target as a dqn update step")
    assert "[target_from_online_network]" in out
    assert out.rstrip().endswith("FAIL")


def test_update_takes_check_updates_options(
    my_steps: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A declared target update passes; the same step undeclared is named target_changed."""
    target = f"{my_steps}:soft_updating"
    argv = ["check", target, "--update", "dqn", "--examples", "20"]
    assert main([*argv, "--target-update", "tau=0.01"]) == 0
    assert "soft-updated (τ = 0.01)" in capsys.readouterr().out
    assert main(argv) == 1
    assert "[target_changed]" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--update", "a2c"], "--update 'a2c' is no step algorithm rlverify knows; known: dqn"),
        (["--update", "dqn", "--target-update", "tau=2"], "--target-update: tau must be in (0, 1]"),
        (["--update", "dqn", "--target-update", "soon"], "--target-update takes tau=..."),
        (["--update", "dqn", "--backend", "numpy"], "--backend numpy applies to --equation"),
        (["--equation", "dqn_loss", "--loss", "huber"], "--loss applies to --update"),
    ],
    ids=["unknown-algorithm", "bad-tau", "bad-spec", "numpy-step", "loss-on-equation"],
)
def test_update_options_that_do_not_fit_are_one_line(
    my_steps: Path, capsys: pytest.CaptureFixture[str], extra: list[str], message: str
) -> None:
    code = main(["check", f"{my_steps}:online_target", *extra])
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1, err
    assert message in err
