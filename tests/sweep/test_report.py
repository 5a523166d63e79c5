"""``rlverify report DIR``: the report follows from the run folders alone (no Ray)."""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from rlverify.cli import main
from rlverify.sweep import stats
from rlverify.sweep.plots import learning_curves
from rlverify.sweep.report import build_report
from tests.helpers import put_not_a_file

SCORES = [10.0, 20.0, 30.0, 40.0, 1000.0]
REACHED_AT = [None, None, (5000, 5.0), (3000, 3.0), (7000, 7.0)]
THRESHOLD = 25.0


def _write_run(root: Path, seed: int, score: float, reached: tuple[int, float] | None) -> None:
    folder = root / "runs" / f"dqn-CartPole-v1-seed{seed}"
    folder.mkdir(parents=True)
    summary: dict[str, Any] = {
        "algo": "dqn", "env_id": "CartPole-v1", "seed": seed, "total_timesteps": 10_000,
        "eval_mean_return": score, "eval_std_return": 1.0, "threshold": THRESHOLD,
        "reached_threshold": score >= THRESHOLD, "train_seconds": 10.0 + seed,
        "train_cpu_seconds": 9.0 + seed,
        "time_to_threshold_steps": None if reached is None else reached[0],
        "time_to_threshold_seconds": None if reached is None else reached[1],
    }  # fmt: skip
    (folder / "summary.json").write_text(json.dumps(summary))
    (folder / "trial.json").write_text(
        json.dumps({"node_id": f"node{seed % 2}", "node_ip": "127.0.0.1", "starts": 1})
    )
    with (folder / "metrics.csv").open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["step", "episode", "return", "length", "exploration", "loss", "time_s"])
        for episode in range(1, 21):
            writer.writerow([episode * 500, episode, score * episode / 20, 10, 0.1, 0.5, episode])
    with (folder / "evaluations.csv").open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["step", "train_seconds", "train_cpu_seconds", "mean_return", "std_return"])
        for k in range(1, 6):
            writer.writerow([k * 2000, k * 2.0, k * 1.5, score * k / 5, 0.0])


@pytest.fixture
def sweep_dir(tmp_path: Path) -> Path:
    for seed, (score, reached) in enumerate(zip(SCORES, REACHED_AT)):
        _write_run(tmp_path, seed, score, reached)
    (tmp_path / "runs" / "dqn-CartPole-v1-seed9").mkdir()  # started, never finished
    engine = {"name": "ray", "version": "2.61.0", "address": None,
              "nodes": [{"node_id": "node0", "node_ip": "127.0.0.1", "cpus": 1.0}]}  # fmt: skip
    (tmp_path / "sweep.json").write_text(json.dumps({"engine": engine, "plan": {"seeds": [0]}}))
    return tmp_path


def test_a_run_whose_final_evaluation_was_interrupted_is_unfinished(sweep_dir: Path) -> None:
    """``rlverify train`` stopped in its final evaluation writes summary.json with a null
    evaluation: not a result (it would count as a score of nothing), an unfinished run."""
    _write_run(sweep_dir, 7, 50.0, None)
    summary_path = sweep_dir / "runs" / "dqn-CartPole-v1-seed7" / "summary.json"
    summary = json.loads(summary_path.read_text())
    summary.update(eval_mean_return=None, eval_std_return=None, reached_threshold=None)
    summary_path.write_text(json.dumps(summary))
    report = build_report(sweep_dir)
    assert [run["seed"] for run in report["runs"]] == [0, 1, 2, 3, 4]
    assert report["unfinished"] == ["dqn-CartPole-v1-seed7", "dqn-CartPole-v1-seed9"]


def test_aggregates_follow_from_the_run_folders(sweep_dir: Path) -> None:
    report = build_report(sweep_dir)
    assert [run["seed"] for run in report["runs"]] == [0, 1, 2, 3, 4]
    assert [run["eval_mean_return"] for run in report["runs"]] == SCORES
    assert report["unfinished"] == ["dqn-CartPole-v1-seed9"]
    (agg,) = report["aggregates"]
    assert agg["n_runs"] == 5
    # One value cut at each end (int(0.25 * 5) = 1): (20 + 30 + 40) / 3.
    assert agg["iqm"] == 30.0
    assert agg["median"] == 30.0
    assert agg["mean"] == 220.0
    assert agg["iqm_ci95"] == list(stats.iqm_ci(SCORES))
    assert agg["success_rate"] == 0.6
    # 3 of 5, exact: P(X >= 3 | p) = 0.025 at 0.14663, P(X <= 3 | p) = 0.025 at 0.94726.
    assert agg["success_ci95"] == pytest.approx([0.1466328, 0.9472550], abs=1e-7)
    timing = agg["time_to_threshold_seconds"]
    # Runs that never got there count as infinitely slow: the median of 3, 5, 7, inf, inf is 7.
    assert timing == {
        "reached": 3,
        "median": 7.0,
        "iqm": None,
        "iqm_ci95": None,
        "cpu_median": None,
    }
    assert agg["train_seconds_total"] == sum(10.0 + s for s in range(5))
    assert agg["train_cpu_seconds_median"] == 11.0
    assert report["statistics"]["bootstrap_resamples"] == stats.BOOTSTRAP_RESAMPLES


def test_each_run_names_the_step_whose_networks_keep_best_kept(sweep_dir: Path) -> None:
    folder = sweep_dir / "runs" / "dqn-CartPole-v1-seed1"
    summary = json.loads((folder / "summary.json").read_text())
    summary["keep_best"] = {"step": 4000, "mean_return": 21.0, "episodes": 10, "seed": 20_000}
    (folder / "summary.json").write_text(json.dumps(summary))
    runs = build_report(sweep_dir)["runs"]
    assert [run["keep_best_step"] for run in runs] == [None, 4000, None, None, None]


def test_engine_names_every_node_that_ran_a_trial(sweep_dir: Path) -> None:
    engine = build_report(sweep_dir)["engine"]
    assert (engine["name"], engine["version"]) == ("ray", "2.61.0")
    assert [(n["node_id"], n["runs"]) for n in engine["nodes"]] == [("node0", 3), ("node1", 2)]


def test_learning_curves_use_the_periodic_evaluations(sweep_dir: Path) -> None:
    report = build_report(sweep_dir)
    ((label, steps, values),) = learning_curves(sweep_dir, report["runs"]).values()
    assert label == "greedy evaluation return"
    np.testing.assert_array_equal(steps, [2000, 4000, 6000, 8000, 10000])
    np.testing.assert_array_equal(values[:, -1], SCORES)


def test_learning_curves_fall_back_to_training_episodes(sweep_dir: Path) -> None:
    for folder in (sweep_dir / "runs").iterdir():
        (folder / "evaluations.csv").unlink(missing_ok=True)
    report = build_report(sweep_dir)
    ((label, steps, values),) = learning_curves(sweep_dir, report["runs"]).values()
    assert label == "training return (mean of last 10)"
    assert steps[-1] == 10_000
    # At the last step the mean of episodes 11-20 of a return rising as score * e / 20.
    np.testing.assert_allclose(values[:, -1], [s * 15.5 / 20 for s in SCORES])


def test_report_command_writes_json_markdown_and_plots(
    sweep_dir: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["report", str(sweep_dir)]) == 0
    out = capsys.readouterr().out
    assert "| DQN | CartPole-v1 | 5 | 30.00 [" in out
    assert "3/5 ≥ 25" in out
    assert "unfinished runs (not in the report): dqn-CartPole-v1-seed9" in out
    first = json.loads((sweep_dir / "report.json").read_text())
    assert first == json.loads(json.dumps(build_report(sweep_dir)))
    markdown = (sweep_dir / "report.md").read_text()
    assert "Agarwal" in markdown
    assert (
        "| dqn-CartPole-v1-seed4 | 1000.00 ± 1.00 | yes | 7000 | 7.0 | 14.0 | 13.0 | node0 |"
        in markdown
    )
    for name in ("curves.png", "returns.png", "profile.png"):
        assert (sweep_dir / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_report_of_a_folder_without_runs_is_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["report", str(tmp_path / "nope")]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert main(["report", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "holds no sweep" in err


# -- malformed run folders and records: one line each, naming the file --------------------------------


def _summary(root: Path, seed: int = 1) -> Path:
    return root / "runs" / f"dqn-CartPole-v1-seed{seed}" / "summary.json"


def _edit_summary(root: Path, **changes: Any) -> None:
    path = _summary(root)
    summary = json.loads(path.read_text())
    for key, value in changes.items():
        if value is _MISSING:
            del summary[key]
        else:
            summary[key] = value
    path.write_text(json.dumps(summary))


_MISSING = object()


def _deep(root: Path) -> None:
    _summary(root).write_text("[" * 100_000 + "]" * 100_000)


def _nan_score(root: Path) -> None:
    _edit_summary(root, eval_mean_return=float("nan"))  # json.dumps writes NaN, which is not JSON


def _corrupt_metrics(root: Path) -> None:
    for folder in (root / "runs").iterdir():  # no evaluations: the curves come from metrics.csv
        (folder / "evaluations.csv").unlink(missing_ok=True)
    (root / "runs" / "dqn-CartPole-v1-seed1" / "metrics.csv").write_text("step,return\n5,x\n")


def _missing_metrics(root: Path) -> None:
    for folder in (root / "runs").iterdir():
        (folder / "evaluations.csv").unlink(missing_ok=True)
    (root / "runs" / "dqn-CartPole-v1-seed1" / "metrics.csv").unlink()


def _corrupt_evaluations(root: Path) -> None:
    path = root / "runs" / "dqn-CartPole-v1-seed1" / "evaluations.csv"
    path.write_text("step,train_seconds,train_cpu_seconds,mean_return,std_return\n1,2,3,x,5\n")


def _key_twice(root: Path) -> None:
    text = _summary(root).read_text()
    _summary(root).write_text(
        text.replace('"eval_mean_return":', '"eval_mean_return": 1e3, "eval_mean_return":')
    )


@pytest.mark.parametrize(
    ("damage", "names"),
    [
        (lambda r: put_not_a_file(_summary(r), "pipe"), ("seed1", "summary.json", "a named pipe")),
        (lambda r: put_not_a_file(_summary(r), "folder"), ("seed1", "summary.json", "a directory")),
        (lambda r: put_not_a_file(_summary(r), "dev-zero"), ("seed1", "summary.json", "a device")),
        (
            lambda r: put_not_a_file(r / "runs" / "dqn-CartPole-v1-seed1" / "evaluations.csv", "pipe"),
            ("seed1", "evaluations.csv", "a named pipe"),
        ),
        (lambda r: put_not_a_file(r / "sweep.json", "pipe"), ("sweep.json", "a named pipe")),
        (_key_twice, ("seed1", "summary.json", "'eval_mean_return' is given twice")),
        (lambda r: _edit_summary(r, eval_std_return=_MISSING), ("seed1", "summary.json", "eval_std_return")),
        (lambda r: _edit_summary(r, eval_mean_return="30"), ("seed1", "summary.json", "eval_mean_return")),
        (lambda r: _edit_summary(r, seed="1"), ("seed1", "summary.json", "seed")),
        (lambda r: _edit_summary(r, threshold="25"), ("seed1", "summary.json", "threshold")),
        (lambda r: _edit_summary(r, algo=["dqn"]), ("seed1", "summary.json", "algo")),
        (lambda r: _edit_summary(r, total_timesteps=-5), ("seed1", "summary.json", "total_timesteps")),
        (_nan_score, ("seed1", "summary.json", "NaN")),
        (_deep, ("seed1", "summary.json", "nested")),
        (
            lambda r: (r / "runs" / "dqn-CartPole-v1-seed1" / "trial.json").write_text(
                json.dumps({"node_id": 5})
            ),
            ("seed1", "trial.json", "node_id"),
        ),
        (
            lambda r: (r / "sweep.json").write_text(json.dumps({"engine": "ray"})),
            ("sweep.json", "engine"),
        ),
        (
            lambda r: (r / "sweep.json").write_text(json.dumps({"engine": {"nodes": [5]}})),
            ("sweep.json", "nodes"),
        ),
        (lambda r: (r / "sweep.json").write_text('{"engine": '), ("sweep.json",)),
        (_corrupt_metrics, ("seed1", "metrics.csv")),
        (_missing_metrics, ("seed1", "metrics.csv")),
        (_corrupt_evaluations, ("seed1", "evaluations.csv")),
    ],
    ids=[
        "summary-a-named-pipe", "summary-a-directory", "summary-a-link-to-dev-zero",
        "evaluations-a-named-pipe", "sweep-a-named-pipe", "summary-a-key-twice", "missing-key", "score-a-string", "seed-a-string", "threshold-a-string", "algo-a-list",
        "negative-steps", "nan-score", "nested-100000-deep", "trial-numeric-node-id",
        "sweep-engine-a-string", "sweep-nodes-not-nodes", "sweep-truncated", "metrics-corrupt",
        "metrics-missing", "evaluations-corrupt",
    ],
)  # fmt: skip
def test_a_malformed_file_is_one_line_naming_it(
    damage: Any, names: tuple[str, ...], sweep_dir: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Each used to be a traceback (or, for NaN, a report.json that is not JSON): now one line that
    names the file and what is wrong in it, and no report is written from it."""
    damage(sweep_dir)
    assert main(["report", str(sweep_dir)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err
    assert err.startswith("rlverify report: error: "), err
    for name in names:
        assert name in err, err
    assert not (sweep_dir / "report.json").exists()


def test_a_run_folder_replaced_by_a_file_is_unfinished_not_left_out(sweep_dir: Path) -> None:
    """``runs/<run>`` that is a file is named with the unfinished runs (it used to vanish from the
    report, a silent "4 of 5 runs")."""
    shutil.rmtree(sweep_dir / "runs" / "dqn-CartPole-v1-seed2")
    (sweep_dir / "runs" / "dqn-CartPole-v1-seed2").write_text("not a folder")
    report = build_report(sweep_dir)
    assert "dqn-CartPole-v1-seed2" in report["unfinished"]


def test_report_json_is_strict_json(sweep_dir: Path) -> None:
    """No NaN or Infinity in report.json, whatever the runs: null where a figure is not finite."""
    assert main(["report", str(sweep_dir)]) == 0

    def refuse(constant: str) -> None:
        raise AssertionError(f"{constant} in report.json")

    json.loads((sweep_dir / "report.json").read_text(), parse_constant=refuse)


def test_every_line_of_the_returns_plot_is_in_its_legend(
    sweep_dir: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """returns.png: the box's median line is named in the legend beside the runs, the IQM and the
    threshold (a line a reader cannot name reads as the mean)."""
    from rlverify.sweep import plots as module

    saved: dict[str, Any] = {}
    monkeypatch.setattr(module, "_save", lambda figure, path: saved.setdefault(path.name, figure))
    module.write_plots(sweep_dir, build_report(sweep_dir))
    (ax,) = saved["returns.png"].axes
    labels = [text.get_text() for text in ax.get_legend().get_texts()]
    assert labels == [
        "median (box: quartiles)",
        "one run (seed)",
        "IQM",
        "threshold",
    ]
