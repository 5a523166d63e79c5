"""A finished run counts in a sweep's report, and in ``sweep --resume``, only where its summary,
its checkpoint and the sweep's plan agree (:mod:`rlverify.sweep.agreement`); each run refused is
named with the reason. One real 300-step run is trained for all of them (seconds)."""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from rlverify.agents.commands import train_command
from rlverify.cli import main
from rlverify.sweep.report import build_report
from tests.helpers import NOT_A_FILE, put_not_a_file
from tests.sweep import fake_ray

RUN = "dqn-CartPole-v1-seed0"
PLAN = {"pairs": [["dqn", "CartPole-v1"]], "seeds": [0], "steps": 300, "eval_every": None,
        "overrides": []}  # fmt: skip
SWEEP = ("sweep", "dqn", "CartPole-v1", "--seeds", "0", "--steps", "300", "--no-progress")


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("trained") / RUN
    code = train_command(
        "dqn", "CartPole-v1", seed=0, steps=300, out=str(folder), resume=False, progress=False
    )
    assert code == 0
    return folder


@pytest.fixture
def sweep(tmp_path: Path, trained: Path) -> Path:
    """A sweep folder holding the trained run, as ``rlverify sweep`` leaves it."""
    shutil.copytree(trained, tmp_path / "runs" / RUN)
    (tmp_path / "sweep.json").write_text(json.dumps({"plan": PLAN, "starts": 1}))
    return tmp_path


def _edit(path: Path, change: Callable[[dict[str, Any]], None]) -> None:
    document = json.loads(path.read_text())
    change(document)
    path.write_text(json.dumps(document))


def _refused(sweep: Path) -> list[dict[str, str]]:
    report = build_report(sweep)
    if report["refused"]:
        assert report["runs"] == []
    return list(report["refused"])


def test_a_run_that_agrees_with_its_plan_is_in_the_report(sweep: Path) -> None:
    report = build_report(sweep)
    assert [run["run"] for run in report["runs"]] == [RUN]
    assert report["refused"] == []


@pytest.mark.parametrize(
    ("change", "why"),
    [
        (
            lambda s: s.update(total_timesteps=999_999),
            "summary.json says 999999 steps, the plan 300",
        ),
        (
            lambda s: s.update(env_id="Acrobot-v1"),
            "summary.json is of dqn on Acrobot-v1 with seed 0, whose folder is "
            "'dqn-Acrobot-v1-seed0'",
        ),
        (
            lambda s: s["config"].update(gamma=0.5),
            "summary.json's config has gamma=0.5, the plan gives 0.995",
        ),
        (
            lambda s: s.update(algo="ppo"),
            "summary.json names the algorithm 'ppo', not dqn, ddpg or sac",
        ),
        (
            lambda s: s.update(algo="sac"),
            "summary.json is of sac on CartPole-v1 with seed 0, whose folder is "
            "'sac-CartPole-v1-seed0'",
        ),
    ],
    ids=["steps", "env-id", "config", "algo", "another-algo"],
)
def test_an_edited_summary_is_refused_and_named(
    sweep: Path, change: Callable[[dict[str, Any]], None], why: str
) -> None:
    _edit(sweep / "runs" / RUN / "summary.json", change)
    assert _refused(sweep) == [{"run": RUN, "why": why}]


def test_a_refusal_quoting_a_huge_value_stays_short(
    sweep: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """An algorithm name of 10 MB in summary.json was quoted whole in the refusal: on the
    terminal, in report.md and in report.json."""
    _edit(sweep / "runs" / RUN / "summary.json", lambda s: s.update(algo="x" * 10_000_000))
    assert main(["report", str(sweep)]) == 0
    out = capsys.readouterr().out
    (refused,) = json.loads((sweep / "report.json").read_text())["refused"]
    assert refused["why"].startswith("summary.json names the algorithm 'xxx")
    assert len(refused["why"]) <= 300
    assert len(out) < 2000 and (sweep / "report.md").stat().st_size < 5000


@pytest.mark.parametrize(
    ("field", "value"),
    [("seeds", [False]), ("steps", "300"), ("overrides", [{"gamma": 0.5}]), ("pairs", "dqn")],
)
def test_a_plan_of_the_wrong_type_is_one_line_not_no_plan(
    sweep: Path, field: str, value: Any, capsys: pytest.CaptureFixture[str]
) -> None:
    """Such a plan was read as no plan at all, and every run counted unchecked."""
    _edit(sweep / "sweep.json", lambda d: d["plan"].update({field: value}))
    assert main(["report", str(sweep)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "sweep.json" in err and f"plan.{field}" in err, err
    assert not (sweep / "report.json").exists()


@pytest.mark.parametrize("what", ["pipe", "folder", "dev-zero"])
def test_a_checkpoint_that_is_not_a_file_is_refused_not_skipped(sweep: Path, what: str) -> None:
    """A checkpoint replaced by a folder, a pipe or a link to /dev/zero was skipped, and the run
    counted without the checkpoint check (a run copied under another seed passed that way)."""
    put_not_a_file(sweep / "runs" / RUN / "checkpoint.pt", what)
    assert _refused(sweep) == [
        {"run": RUN, "why": f"checkpoint.pt is {NOT_A_FILE[what]}, not a checkpoint file"}
    ]


def test_a_run_copied_under_another_seed_is_refused_by_its_checkpoint(sweep: Path) -> None:
    """The folder and summary say seed 1, the checkpoint was trained with seed 0."""
    other = sweep / "runs" / "dqn-CartPole-v1-seed1"
    shutil.move(sweep / "runs" / RUN, other)
    _edit(other / "summary.json", lambda s: s.update(seed=1))
    _edit(sweep / "sweep.json", lambda d: d["plan"].update(seeds=[1]))
    assert _refused(sweep) == [
        {"run": "dqn-CartPole-v1-seed1", "why": "checkpoint.pt is of 'CartPole-v1' with seed 0"}
    ]


def test_a_run_trained_without_the_plans_overrides_is_refused(sweep: Path) -> None:
    _edit(sweep / "sweep.json", lambda d: d["plan"].update(overrides=["gamma=0.5"]))
    (refused,) = _refused(sweep)
    assert refused["why"] == "summary.json's config has gamma=0.995, the plan gives 0.5"


def test_a_run_the_plan_never_named_is_refused(sweep: Path) -> None:
    _edit(sweep / "sweep.json", lambda d: d["plan"].update(seeds=[5]))
    (refused,) = _refused(sweep)
    assert refused["why"] == "the sweep's plan has no run of dqn on CartPole-v1 with seed 0"


def test_the_report_command_names_each_refused_run(
    sweep: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    _edit(sweep / "runs" / RUN / "summary.json", lambda s: s.update(total_timesteps=1500))
    assert main(["report", str(sweep)]) == 0
    out = capsys.readouterr().out
    assert f"refused (not in the report): {RUN}: summary.json says 1500 steps, the plan 300" in out
    assert "Refused (not a run of this sweep's plan)" in (sweep / "report.md").read_text()
    assert json.loads((sweep / "report.json").read_text())["refused"][0]["run"] == RUN


def test_resume_refuses_a_sweep_holding_a_run_that_is_not_its_own(
    sweep: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """Before Ray starts: one line naming the run and why; the folder is left as it was."""
    started = fake_ray.install(monkeypatch)
    _edit(sweep / "runs" / RUN / "summary.json", lambda s: s.update(total_timesteps=999_999))
    assert main([*SWEEP, "--out", str(sweep), "--resume"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert f"{RUN}: summary.json says 999999 steps, the plan 300" in err
    assert started == []


def test_resume_evaluates_a_run_whose_final_evaluation_was_interrupted(
    sweep: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Such a run has a summary with a null score: it is pending, so its trial runs (and
    ``train --resume`` only evaluates it); the sweep used to end at once, "unfinished runs"."""
    started = fake_ray.install(monkeypatch)

    def interrupted(summary: dict[str, Any]) -> None:
        summary.update(eval_mean_return=None, eval_std_return=None, eval_interrupted=True)

    _edit(sweep / "runs" / RUN / "summary.json", interrupted)
    with pytest.raises(fake_ray.RayStarted):
        main([*SWEEP, "--out", str(sweep), "--resume"])
    assert len(started) == 1


def test_resume_of_a_finished_sweep_starts_no_trial(
    sweep: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    started = fake_ray.install(monkeypatch)
    assert main([*SWEEP, "--out", str(sweep), "--resume"]) == 0
    assert started == []
