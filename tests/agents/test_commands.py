"""``rlverify train`` and ``rlverify evaluate``: outputs, one-line errors, signals and resume."""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import functools
import io
import json
import signal
from collections.abc import Callable
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pytest
import torch

from rlverify.agents import DDPG, DQN
from rlverify.agents.commands import (
    CHECKPOINT,
    EVALUATIONS,
    METRICS,
    read_evaluations,
    time_to_threshold,
)
from rlverify.agents.config import replace_config
from rlverify.agents.presets import THRESHOLDS
from rlverify.cli import main
from tests.agents.conftest import NAN_REWARD_ENV, agent_state, state_equal
from tests.agents.hooked_child import Child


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


SHORT_RUN = ("train", "dqn", "CartPole-v1", "--steps", "1200", "--no-progress")
"""The short DQN run several tests train (with ``--out`` and their options)."""


ShortRun = Callable[..., tuple[int, str, Path]]
"""``SHORT_RUN`` with the given extra arguments: its exit code, standard output and run folder."""


@pytest.fixture(scope="module")
def shared_short_runs(tmp_path_factory: pytest.TempPathFactory) -> ShortRun:
    """Short runs that several tests read and none changes, each trained once per module: the runs
    are deterministic, so a second training of the same command would write the same folder."""

    @functools.cache
    def run(*extra: str) -> tuple[int, str, Path]:
        out = tmp_path_factory.mktemp("short-run") / "run"
        printed = io.StringIO()
        with contextlib.redirect_stdout(printed):
            code = main([*SHORT_RUN, "--out", str(out), *extra])
        return code, printed.getvalue(), out

    return run


@pytest.mark.slow
def test_train_writes_the_run_directory(
    shared_short_runs: ShortRun, capsys: pytest.CaptureFixture[str]
) -> None:
    code, stdout, out = shared_short_runs()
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
        (["evaluate", "{tmp}/missing"], "/missing' does not exist"),
        (["evaluate", "{tmp}"], "no checkpoint file at"),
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


# ``rlverify train`` in a child that sends itself SIGTERM once step ``at`` has ended (the
# ``sigterm-at-step`` hook): the signal arrives mid-run at that step on any machine, however loaded,
# without a sleep.
@pytest.mark.slow
def test_sigterm_saves_and_resume_equals_uninterrupted(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """SIGTERM mid-run: exit 143, a one-line resume hint, a complete checkpoint at the step the
    signal came in; --resume then ends exactly where the uninterrupted run ends (metrics.csv and
    every saved state)."""
    steps, at = "2500", 1000
    interrupted = tmp_path / "interrupted"
    argv = ["train", "dqn", "CartPole-v1", "--steps", steps, "--out", str(interrupted)]
    child = Child(tmp_path, f"sigterm-at-step:{at}", *argv, "--no-progress")
    child.wait_for(f"training DQN on CartPole-v1 (seed 0) to step {steps} in {interrupted}")
    code, lines = child.release()
    assert code == 128 + signal.SIGTERM, lines
    assert len(lines) == 1, lines
    assert f"SIGTERM at step {at}" in lines[0]
    assert f"rlverify train dqn CartPole-v1 --seed 0 --out {interrupted} --resume" in lines[0]
    stopped = DQN.load(interrupted / CHECKPOINT)
    assert stopped.num_timesteps == at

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


def _summary(path: Path) -> dict[str, Any]:
    result: dict[str, Any] = json.loads((path / "summary.json").read_text())
    return result


def _short_run(capsys: pytest.CaptureFixture[str], out: Path, *extra: str) -> tuple[int, str, str]:
    return _run(capsys, *SHORT_RUN, "--out", str(out), *extra)


@pytest.mark.slow
def test_train_says_which_networks_keep_best_kept(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """With keep_best_every, summary.json and the last line name the step whose networks the run
    ended with (the checkpoint's), and its score; without it, summary.json's keep_best is null."""
    out = tmp_path / "kept"
    code, stdout, _ = _short_run(capsys, out, "--set", "keep_best_every=400")
    assert code == 0
    kept = _summary(out)["keep_best"]
    agent = DQN.load(out / CHECKPOINT)
    assert agent.keep_best is not None
    assert kept == {
        "step": agent.keep_best.step,
        "mean_return": agent.keep_best.mean_return,
        "episodes": 10,
        "seed": 20_000,
    }
    assert kept["step"] in (400, 800, 1200)
    assert f"the networks of step {kept['step']}, which scored {kept['mean_return']:.2f}" in stdout

    code, stdout, _ = _short_run(capsys, tmp_path / "last", "--set", "keep_best_every=None")
    assert code == 0
    assert _summary(tmp_path / "last")["keep_best"] is None
    assert "keep_best_every" not in stdout


def test_set_overrides_train_with_the_values_and_record_them(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """--set FIELD=VALUE reaches the agent: summary.json's config and the checkpoint's carry it,
    and summary.json's overrides name the fields that differ from the preset."""
    out = tmp_path / "run"
    # learning_rate=0.002 is the preset's own value: set, but not an override.
    code, _, _ = _short_run(
        capsys, out, "--set", "gamma=0.9", "--set", "learning_rate=0.002",
        "--set", "hidden_sizes=32,16", "--set", "max_grad_norm=None", "--set", "loss=huber",
    )  # fmt: skip
    assert code == 0
    summary = _summary(out)
    config = summary["config"]
    assert (config["gamma"], config["learning_rate"]) == (0.9, 0.002)
    assert (config["hidden_sizes"], config["max_grad_norm"], config["loss"]) == (
        [32, 16],
        None,
        "huber",
    )
    assert summary["overrides"] == {
        "gamma": 0.9,
        "hidden_sizes": [32, 16],
        "max_grad_norm": None,
        "loss": "huber",
    }
    agent = DQN.load(out / CHECKPOINT)
    assert agent.config.gamma == 0.9
    assert agent.config.hidden_sizes == (32, 16)
    assert next(agent.q_network.parameters()).shape == (32, 4)


@pytest.mark.parametrize(
    ("item", "match"),
    [
        ("nosuch=1", "--set nosuch=1: DQNConfig has no field 'nosuch'; fields: total_timesteps, "),
        ("gamma=abc", "--set gamma=abc: DQNConfig.gamma (float) takes a real number, got 'abc'"),
        ("gamma=1.5", "--set gamma=1.5: DQNConfig.gamma must be <= 1.0, got 1.5"),
        ("batch_size=12.5", "DQNConfig.batch_size (int) takes an integer, got '12.5'"),
        ("loss=l1", "DQNConfig.loss (Literal['mse', 'huber']) takes one of mse, huber, got 'l1'"),
        ("double_q=maybe", "DQNConfig.double_q (bool) takes true or false, got 'maybe'"),
        ("hidden_sizes=64,x", "takes comma-separated integers, e.g. 64,64, got '64,x'"),
        ("hidden_sizes=0,4", "DQNConfig.hidden_sizes must hold positive integers, got (0, 4)"),
        ("gamma", "--set takes FIELD=VALUE, got 'gamma'"),
    ],
)
def test_bad_overrides_exit_two_with_one_line_naming_the_field(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], item: str, match: str
) -> None:
    code, _, err = _short_run(capsys, tmp_path / "bad", "--set", item)
    assert match in _one_line_error(code, err)
    assert not (tmp_path / "bad").exists()


def test_resume_refuses_overrides_that_contradict_the_checkpoint(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    DQN("CartPole-v1", replace_config(DQN.default_config("CartPole-v1"), gamma=0.9)).save(
        tmp_path / CHECKPOINT
    )
    code, _, err = _run(
        capsys, "train", "dqn", "CartPole-v1", "--out", str(tmp_path), "--resume",
        "--set", "gamma=0.95", "--no-progress",
    )  # fmt: skip
    line = _one_line_error(code, err)
    assert "--set gamma=0.95 contradicts" in line
    assert "which was trained with gamma=0.9" in line


@pytest.mark.slow
def test_resume_accepts_overrides_the_checkpoint_agrees_with(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "run"
    code, _, _ = _short_run(capsys, out, "--set", "gamma=0.9", "--steps", "300")
    assert code == 0
    code, _, _ = _short_run(capsys, out, "--set", "gamma=0.9", "--resume", "--steps", "400")
    assert code == 0
    assert _summary(out)["config"]["gamma"] == 0.9
    assert _summary(out)["total_timesteps"] == 400


@pytest.mark.slow
def test_eval_every_adds_evaluations_without_changing_the_run(
    shared_short_runs: ShortRun,
) -> None:
    """--eval-every 300 evaluates at steps 300, 600, 900 and the final 1200 into evaluations.csv;
    the run itself (metrics, weights) is bit for bit the one without it, and the last row is the
    summary's evaluation."""
    code, _, plain = shared_short_runs()
    assert code == 0
    code, _, evaluated = shared_short_runs("--eval-every", "300")
    assert code == 0
    assert _metrics(plain) == _metrics(evaluated)
    assert state_equal(
        agent_state(DQN.load(plain / CHECKPOINT)), agent_state(DQN.load(evaluated / CHECKPOINT))
    )
    rows = read_evaluations(evaluated / EVALUATIONS)
    assert [row["step"] for row in rows] == [300, 600, 900, 1200]
    summary = _summary(evaluated)
    assert rows[-1]["mean_return"] == summary["eval_mean_return"]
    assert rows[-1]["train_seconds"] == summary["train_seconds"]
    assert [row["train_seconds"] for row in rows] == sorted(row["train_seconds"] for row in rows)
    assert [row["step"] for row in read_evaluations(plain / EVALUATIONS)] == [1200]
    # Each periodic evaluation scores the policy of its step: the same as evaluating then.
    agent = DQN.from_preset("CartPole-v1")
    agent.learn(1200, callback=lambda a: a.num_timesteps < 600)
    assert agent.evaluate(20, 10_000)[0] == rows[1]["mean_return"]


@pytest.mark.slow
def test_evaluation_time_is_not_training_time(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """With clocks (wall and CPU) that an evaluation moves by 1000 s, train_seconds,
    train_cpu_seconds and every time_s stay below 1000: the evaluations' time is left out, as
    --eval-every promises."""
    import rlverify.agents.base as base

    clock = [0.0]

    def perf_counter() -> float:
        clock[0] += 1e-6
        return clock[0]

    cpu = [0.0]

    def process_time() -> float:
        cpu[0] += 1e-6
        return cpu[0]

    real_evaluate = base.OffPolicyAgent.evaluate

    def slow_evaluate(self: Any, n_episodes: int = 20, seed: int = 10_000) -> tuple[float, float]:
        clock[0] += 1000.0
        cpu[0] += 1000.0
        return real_evaluate(self, n_episodes, seed)

    monkeypatch.setattr(
        base, "time", SimpleNamespace(perf_counter=perf_counter, process_time=process_time)
    )
    monkeypatch.setattr(base.OffPolicyAgent, "evaluate", slow_evaluate)
    out = tmp_path / "run"
    code, _, _ = _short_run(capsys, out, "--eval-every", "300", "--set", "keep_best_every=None")
    assert code == 0
    summary = _summary(out)
    assert summary["train_seconds"] < 1.0
    assert summary["train_cpu_seconds"] < 1.0
    last = max(read_evaluations(out / EVALUATIONS), key=lambda r: r["step"])
    assert last["train_seconds"] < 1.0
    assert last["train_cpu_seconds"] < 1.0
    with (out / METRICS).open() as handle:
        assert max(float(row["time_s"]) for row in csv.DictReader(handle)) < 1.0

    # Keep-best's scoring is part of the algorithm: its time is training time (scored at steps 400,
    # 800 and 1200), and the --eval-every evaluations still are not.
    code, _, _ = _short_run(capsys, tmp_path / "kept", "--eval-every", "300",
                            "--set", "keep_best_every=400")  # fmt: skip
    assert code == 0
    summary = _summary(tmp_path / "kept")
    assert 3000.0 <= summary["train_seconds"] < 3001.0
    assert 3000.0 <= summary["train_cpu_seconds"] < 3001.0


@pytest.mark.slow
def test_resume_keeps_the_evaluations_up_to_the_checkpoint(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], shared_short_runs: ShortRun
) -> None:
    """A run stopped at 600 steps with evaluations every 300 and resumed to 1200 has the same
    evaluations as the uninterrupted run, even when rows after the checkpoint were written."""
    code, _, whole = shared_short_runs("--eval-every", "300")
    assert code == 0
    part = tmp_path / "part"
    code, _, _ = _short_run(capsys, part, "--eval-every", "300", "--steps", "600")
    assert code == 0
    with (part / EVALUATIONS).open("a") as handle:  # a row the killed run wrote after its save
        handle.write("900.0,1.0,1.0,-5.0,0.0\n")
    code, _, _ = _short_run(capsys, part, "--eval-every", "300", "--resume")
    assert code == 0

    def scores(path: Path) -> list[tuple[float, float]]:
        return [(r["step"], r["mean_return"]) for r in read_evaluations(path / EVALUATIONS)]

    # The stopped run's final evaluation at 600 is a row of its own, as a periodic one would be.
    assert scores(part) == scores(whole)


def test_time_to_threshold_is_the_first_evaluation_at_or_above_it() -> None:
    rows = [
        {"step": 100.0, "train_seconds": 1.0, "train_cpu_seconds": 0.5, "mean_return": 10.0},
        {"step": 200.0, "train_seconds": 2.5, "train_cpu_seconds": 2.0, "mean_return": 475.0},
        {"step": 300.0, "train_seconds": 4.0, "train_cpu_seconds": 3.0, "mean_return": 500.0},
    ]
    assert time_to_threshold(rows, 475.0) == (200, 2.5, 2.0)
    assert time_to_threshold(rows, 501.0) == (None, None, None)
    assert time_to_threshold(rows, None) == (None, None, None)


def test_presets_lists_the_four_presets(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = _run(capsys, "presets")
    assert code == 0
    lines = out.splitlines()
    assert lines[1].split() == ["dqn", "CartPole-v1", "475", "60000"]
    assert [line.split()[:2] for line in lines[1:5]] == [
        ["dqn", "CartPole-v1"], ["dqn", "Acrobot-v1"], ["ddpg", "Pendulum-v1"],
        ["ddpg", "MountainCarContinuous-v0"],
    ]  # fmt: skip


def test_presets_prints_every_field_with_its_value_and_doc(
    capsys: pytest.CaptureFixture[str],
) -> None:
    code, out, _ = _run(capsys, "presets", "ddpg", "Pendulum-v1")
    assert code == 0
    rows = {line.split()[0]: line for line in out.splitlines()[1:]}
    config = DDPG.default_config("Pendulum-v1")
    assert list(rows) == [field.name for field in dataclasses.fields(config)]
    assert rows["total_timesteps"].split()[:3] == ["total_timesteps", "int", "15000"]
    assert rows["gamma"].split()[2] == "0.98"
    assert "64,64" in rows["actor_hidden_sizes"]
    assert rows["tau"].endswith(
        "Soft target update rate τ of both target networks, applied after every gradient step"
    )
    assert "threshold -200" in out.splitlines()[0]
    code, out, _ = _run(capsys, "presets", "dqn", "MountainCar-v0")
    assert "DQN defaults (no preset for MountainCar-v0; presets: CartPole-v1, Acrobot-v1)" in out
    assert (
        "500" in {line.split()[0]: line for line in out.splitlines()[1:]}["target_update_interval"]
    )


def test_train_help_shows_defaults_and_the_ctrl_c_checkpoint(
    capsys: pytest.CaptureFixture[str],
) -> None:
    with pytest.raises(SystemExit):
        main(["train", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "random seed of the run (default: 0)" in text
    assert "default: runs/ALGO-ENV_ID-seedSEED" in text
    assert (
        "Ctrl-C (or SIGTERM) stops after the current step and saves a resumable checkpoint" in text
    )
    assert "--set FIELD=VALUE" in text
    assert "--eval-every N" in text


@pytest.mark.parametrize(("eval_every", "first"), [(None, None), (100, 100)])
def test_time_to_threshold_is_measured_only_with_eval_every(
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
    eval_every: int | None,
    first: int | None,
) -> None:
    """Without --eval-every the only evaluation is the last one, which says whether the run ended
    at its threshold, not when it got there: time_to_threshold_* is null then, not the run's last
    step."""
    monkeypatch.setitem(THRESHOLDS, ("dqn", "CartPole-v1"), 1.0)
    out = tmp_path / "run"
    extra = [] if eval_every is None else ["--eval-every", str(eval_every)]
    code, _, _ = _run(capsys, "train", "dqn", "CartPole-v1", "--steps", "300", "--out", str(out),
                      "--no-progress", *extra)  # fmt: skip
    assert code == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["reached_threshold"] is True
    assert summary["time_to_threshold_steps"] == first
    assert (summary["time_to_threshold_seconds"] is None) == (first is None)
