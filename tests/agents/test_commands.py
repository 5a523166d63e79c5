"""``rlverify train`` and ``rlverify evaluate``: outputs, one-line errors, signals and resume."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from rlverify.agents import DQN
from rlverify.agents.commands import CHECKPOINT, METRICS
from rlverify.cli import main
from tests.agents.conftest import NAN_REWARD_ENV, agent_state, state_equal


def _run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def _one_line_error(code: int, err: str) -> str:
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err
    return lines[0]


def _metrics(path: Path) -> list[dict[str, str]]:
    """Rows of metrics.csv without the wall-clock columns."""
    with (path / METRICS).open() as handle:
        return [{k: v for k, v in row.items() if "time" not in k} for row in csv.DictReader(handle)]


@pytest.mark.slow
def test_train_writes_the_run_directory(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run"
    code, stdout, _ = _run(
        capsys, "train", "dqn", "CartPole-v1", "--steps", "1200", "--out", str(out), "--no-progress"
    )
    assert code == 0
    assert {p.name for p in out.iterdir()} >= {
        CHECKPOINT,
        METRICS,
        "learning_curve.png",
        "summary.json",
    }
    summary = json.loads((out / "summary.json").read_text())
    for key in ("algo", "env_id", "seed", "total_timesteps", "eval_mean_return", "eval_std_return",
                "eval_episodes", "train_seconds"):  # fmt: skip
        assert key in summary
    assert summary["algo"] == "dqn"
    assert summary["total_timesteps"] == 1200
    assert summary["eval_episodes"] == 20
    header = (out / METRICS).read_text().splitlines()[0].split(",")
    assert header[:5] == ["step", "episode", "return", "length", "exploration"]
    assert "loss" in header
    assert any("time" in column for column in header)
    assert (out / "learning_curve.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "evaluation over 20 episodes" in stdout

    code, stdout, _ = _run(capsys, "evaluate", str(out), "--episodes", "20")
    assert code == 0
    assert f"{summary['eval_mean_return']:.2f} ± {summary['eval_std_return']:.2f}" in stdout


@pytest.mark.slow
def test_same_seed_same_metrics_and_weights(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    for name in ("a", "b"):
        code, _, _ = _run(
            capsys,
            "train",
            "ddpg",
            "Pendulum-v1",
            "--steps",
            "1100",
            "--seed",
            "3",
            "--out",
            str(tmp_path / name),
            "--no-progress",
        )
        assert code == 0
    assert _metrics(tmp_path / "a") == _metrics(tmp_path / "b")
    first = torch.load(tmp_path / "a" / CHECKPOINT, weights_only=True)["modules"]
    second = torch.load(tmp_path / "b" / CHECKPOINT, weights_only=True)["modules"]
    assert state_equal(first, second)


@pytest.mark.parametrize(
    ("argv", "match"),
    [
        (
            ["train", "dqn", "NoSuchEnv-v0", "--steps", "10"],
            "cannot make environment 'NoSuchEnv-v0'",
        ),
        (
            ["train", "dqn", "Pendulum-v1", "--steps", "10"],
            "DQN needs a Discrete action space; Pendulum-v1 has Box",
        ),
        (
            ["train", "ddpg", "CartPole-v1", "--steps", "10"],
            "DDPG needs a Box action space; CartPole-v1 has Discrete",
        ),
        (
            ["train", "dqn", "CartPole-v1", "--steps", "0"],
            "--steps must be a positive number of steps, got 0",
        ),
        (
            ["train", "dqn", "CartPole-v1", "--steps", "-3"],
            "--steps must be a positive number of steps, got -3",
        ),
        (
            ["train", "dqn", "CartPole-v1", "--seed", "-1"],
            "seed must be a non-negative integer, got -1",
        ),
        (["train", "dqn", "CartPole-v1", "--resume"], "nothing to resume: no checkpoint.pt in"),
        (["evaluate", "{tmp}/missing"], "no checkpoint file at"),
    ],
)
def test_user_errors_are_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], argv: list[str], match: str
) -> None:
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    if argv[0] == "train":
        argv += ["--out", str(tmp_path / "out"), "--no-progress"]
    code, _, err = _run(capsys, *argv)
    line = _one_line_error(code, err)
    assert match in line


def test_corrupt_checkpoint_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / CHECKPOINT).write_bytes(b"\x00garbage")
    code, _, err = _run(capsys, "evaluate", str(tmp_path))
    assert "not a readable checkpoint" in _one_line_error(code, err)


def test_existing_run_is_not_overwritten(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    DQN("CartPole-v1").save(tmp_path / CHECKPOINT)
    code, _, err = _run(
        capsys, "train", "dqn", "CartPole-v1", "--out", str(tmp_path), "--no-progress"
    )
    assert "already holds a run; pass --resume" in _one_line_error(code, err)
    code, _, err = _run(
        capsys, "train", "dqn", "CartPole-v1", "--seed", "5", "--resume", "--out", str(tmp_path)
    )
    assert "with seed 0, not CartPole-v1 with seed 5" in _one_line_error(code, err)


def test_non_finite_loss_is_one_line_and_keeps_the_checkpoint(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """The NaN-reward env diverges after step 300; with a checkpoint every 1100 steps the one of
    step 1100 survives the divergence untouched."""
    import rlverify.agents.commands as commands

    monkeypatch.setattr(commands, "CHECKPOINT_EVERY", 1100)
    monkeypatch.setattr("tests.agents.conftest.NaNRewardCartPole.__init__.__defaults__", (1500,))
    out = tmp_path / "nan"
    code, _, err = _run(
        capsys,
        "train",
        "dqn",
        NAN_REWARD_ENV,
        "--steps",
        "3000",
        "--out",
        str(out),
        "--no-progress",
    )
    line = _one_line_error(code, err)
    assert "DQN loss became nan at step" in line
    assert "the checkpoint of step 1100" in line
    assert "is kept" in line
    assert DQN.load(out / CHECKPOINT).num_timesteps == 1100


@pytest.mark.slow
def test_sigterm_saves_and_resume_equals_uninterrupted(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """SIGTERM mid-run: exit 143, a one-line resume hint, a complete checkpoint; --resume then ends
    exactly where the uninterrupted run ends (metrics.csv and every saved state)."""
    steps = "2500"
    interrupted = tmp_path / "interrupted"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    process = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "rlverify",
            "train",
            "dqn",
            "CartPole-v1",
            "--steps",
            steps,
            "--out",
            str(interrupted),
            "--no-progress",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    assert process.stdout is not None
    assert "training DQN on CartPole-v1" in process.stdout.readline()
    time.sleep(0.6)
    process.send_signal(signal.SIGTERM)
    _, stderr = process.communicate(timeout=60)
    if process.returncode == 0:
        pytest.skip("the run finished before the signal arrived (machine too fast)")
    assert process.returncode == 128 + signal.SIGTERM
    lines = stderr.strip().splitlines()
    assert len(lines) == 1, stderr
    assert "SIGTERM at step" in lines[0]
    assert f"rlverify train dqn CartPole-v1 --seed 0 --out {interrupted} --resume" in lines[0]
    stopped = DQN.load(interrupted / CHECKPOINT)
    assert 0 < stopped.num_timesteps < int(steps)

    code, _, _ = _run(
        capsys,
        "train",
        "dqn",
        "CartPole-v1",
        "--out",
        str(interrupted),
        "--resume",
        "--steps",
        steps,
        "--no-progress",
    )
    assert code == 0
    whole = tmp_path / "whole"
    code, _, _ = _run(
        capsys,
        "train",
        "dqn",
        "CartPole-v1",
        "--steps",
        steps,
        "--out",
        str(whole),
        "--no-progress",
    )
    assert code == 0
    assert _metrics(interrupted) == _metrics(whole)
    assert state_equal(
        agent_state(DQN.load(interrupted / CHECKPOINT)), agent_state(DQN.load(whole / CHECKPOINT))
    )


def test_progress_bar_goes_to_stderr(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Without --no-progress a tqdm bar (steps/s and the recent return) is drawn on stderr."""
    code, _, err = _run(
        capsys, "train", "dqn", "CartPole-v1", "--steps", "300", "--out", str(tmp_path / "p")
    )
    assert code == 0
    assert "DQN CartPole-v1" in err
    assert "step/s" in err
    assert "return" in err
