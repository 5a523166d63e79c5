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
