"""``rlverify sweep`` on a real Ray: a local sweep, a two-node cluster, a worker and a driver killed.

Each trial must end exactly where ``rlverify train`` of the same seed ends, however often it was
stopped: the same metrics.csv (apart from wall-clock columns), evaluations and checkpoint, bit for
bit. Every node is on this machine (tests/sweep/conftest.py); ``nox -s sweep`` runs these.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

ray = pytest.importorskip("ray")

from ray import tune  # noqa: E402
from ray.cluster_utils import Cluster  # noqa: E402

from rlverify.agents import DQN  # noqa: E402
from rlverify.agents.commands import (  # noqa: E402
    CHECKPOINT,
    EVALUATIONS,
    read_evaluations,
    train_command,
)
from rlverify.cli import main  # noqa: E402
from rlverify.sweep.engine import run_sweep  # noqa: E402
from rlverify.sweep.plan import Plan  # noqa: E402
from tests.agents.conftest import agent_state, state_equal  # noqa: E402
from tests.agents.test_commands import _metrics  # noqa: E402

pytestmark = [pytest.mark.ray, pytest.mark.slow]

FAST = ("learning_starts=255",)  # learning from step 256 (a batch of 256), so a short run learns


def _reference(tmp_path: Path, seed: int, steps: int, eval_every: int | None) -> Path:
    """The same run made by ``rlverify train`` in this process, without Ray."""
    out = tmp_path / "reference" / f"seed{seed}"
    code = train_command(
        "dqn", "CartPole-v1", seed=seed, steps=steps, out=str(out), resume=False,
        progress=False, overrides=FAST, eval_every=eval_every,
    )  # fmt: skip
    assert code == 0
    return out


def _evaluations(folder: Path) -> list[tuple[float, float, float]]:
    """The evaluations without their clocks."""
    rows = read_evaluations(folder / EVALUATIONS)
    return [(row["step"], row["mean_return"], row["std_return"]) for row in rows]


def _assert_same_run(folder: Path, reference: Path) -> None:
    assert _metrics(folder) == _metrics(reference)
    assert _evaluations(folder) == _evaluations(reference)
    assert state_equal(
        agent_state(DQN.load(folder / CHECKPOINT)), agent_state(DQN.load(reference / CHECKPOINT))
    )
    mine = json.loads((folder / "summary.json").read_text())
    theirs = json.loads((reference / "summary.json").read_text())
    for key in ("eval_mean_return", "eval_std_return", "time_to_threshold_steps", "config"):
        assert mine[key] == theirs[key], key


def _trial(root: Path, seed: int) -> dict[str, Any]:
    result: dict[str, Any] = json.loads(
        (root / "runs" / f"dqn-CartPole-v1-seed{seed}" / "trial.json").read_text()
    )
    return result


def test_two_seed_sweep_runs_what_train_runs(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """``rlverify sweep dqn CartPole-v1 --seeds 0-1``: two run folders that are the runs
    ``rlverify train`` makes, and a report.json whose numbers are theirs."""
    out = tmp_path / "sweep"
    argv = ["sweep", "dqn", "CartPole-v1", "--seeds", "0-1", "--steps", "600", "--eval-every",
            "200", "--set", FAST[0], "--out", str(out), "--no-progress"]  # fmt: skip
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert "dqn-CartPole-v1-seed0: " in printed and "dqn-CartPole-v1-seed1: " in printed
    assert "| DQN | CartPole-v1 | 2 |" in printed
    report = json.loads((out / "report.json").read_text())
    assert report["engine"]["name"] == "ray"
    assert report["engine"]["version"] == ray.__version__
    assert len(report["engine"]["nodes"]) == 1
    for seed in (0, 1):
        folder = out / "runs" / f"dqn-CartPole-v1-seed{seed}"
        _assert_same_run(folder, _reference(tmp_path, seed, 600, 200))
        summary = json.loads((folder / "summary.json").read_text())
        (run,) = [r for r in report["runs"] if r["seed"] == seed]
        for key in ("eval_mean_return", "reached_threshold", "time_to_threshold_steps",
                    "time_to_threshold_seconds", "train_seconds"):  # fmt: skip
            assert run[key] == summary[key]
        assert (run["algo"], run["env_id"]) == ("dqn", "CartPole-v1")
    (aggregate,) = report["aggregates"]
    assert aggregate["n_runs"] == 2
    assert aggregate["success_rate"] == 0.0
    for name in ("report.md", "curves.png", "returns.png", "profile.png"):
        assert (out / name).is_file()
    # A second sweep into the same folder is refused; --resume has nothing left to run.
    assert main(argv) == 2
    assert "already holds a sweep; pass --resume" in capsys.readouterr().err
    assert main([*argv, "--resume"]) == 0
    assert _trial(out, 0)["starts"] == 1


@pytest.fixture
def two_nodes() -> Iterator[Cluster]:
    cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 1})
    try:
        cluster.add_node(num_cpus=1)
        cluster.wait_for_nodes()
        yield cluster
    finally:
        cluster.shutdown()


class _LoseRunFolder(tune.Callback):  # type: ignore[misc]
    """Delete a finished trial's run folder, as if it were on a node whose disk the driver cannot
    see: the sweep must bring it back from Tune's storage path."""

    def __init__(self, root: Path) -> None:
        self.root = root
        self.lost: list[str] = []

    def on_trial_complete(self, iteration: int, trials: list[Any], trial: Any, **info: Any) -> None:
        name = trial.config["trial"]["name"]
        shutil.rmtree(self.root / "runs" / name)
        self.lost.append(name)


def test_trials_run_on_both_nodes_of_a_cluster(tmp_path: Path, two_nodes: Cluster) -> None:
    """Two nodes with one CPU each and two one-CPU trials: one trial on each node, and the report's
    engine names both nodes. The run folders, deleted as each trial ends, come back from Tune's
    storage path whole."""
    plan = Plan(pairs=(("dqn", "CartPole-v1"),), seeds=(0, 1), steps=600, overrides=FAST)
    loser = _LoseRunFolder(tmp_path / "sweep")
    report = run_sweep(
        plan,
        tmp_path / "sweep",
        address=two_nodes.address,
        storage=str(tmp_path / "storage"),
        progress=False,
        callbacks=[loser],
    )
    assert sorted(loser.lost) == ["dqn-CartPole-v1-seed0", "dqn-CartPole-v1-seed1"]
    assert (tmp_path / "storage").is_dir()
    nodes = report["engine"]["nodes"]
    assert report["engine"]["address"] == two_nodes.address
    assert len(nodes) == 2
    assert sorted(node["runs"] for node in nodes) == [1, 1]
    assert {run["node_id"] for run in report["runs"]} == {node["node_id"] for node in nodes}
    for seed in (0, 1):
        _assert_same_run(
            tmp_path / "sweep" / "runs" / f"dqn-CartPole-v1-seed{seed}",
            _reference(tmp_path, seed, 600, None),
        )


class _KillWorkerOnce(tune.Callback):  # type: ignore[misc]
    """SIGKILL the trial's worker process at its first checkpoint past ``after`` steps."""

    def __init__(self, after: int) -> None:
        self.after = after
        self.killed_at: int | None = None

    def on_trial_result(
        self, iteration: int, trials: list[Any], trial: Any, result: dict[str, Any], **info: Any
    ) -> None:
        if self.killed_at is None and not result["done"] and result["step"] >= self.after:
            self.killed_at = result["step"]
            os.kill(result["pid"], signal.SIGKILL)


def test_a_killed_worker_is_retried_from_its_checkpoint_bit_for_bit(tmp_path: Path) -> None:
    steps = 3000
    plan = Plan(
        pairs=(("dqn", "CartPole-v1"),), seeds=(0,), steps=steps, eval_every=500, overrides=FAST
    )
    killer = _KillWorkerOnce(after=1000)
    run_sweep(plan, tmp_path / "sweep", checkpoint_every=500, progress=False, callbacks=[killer])
    assert killer.killed_at is not None and killer.killed_at < steps
    trial = _trial(tmp_path / "sweep", 0)
    assert trial["starts"] == 2
    # The second start continued from a checkpoint at or after the one the kill followed.
    assert trial["started_at_steps"][0] == 0
    assert killer.killed_at <= trial["started_at_steps"][1] < steps
    _assert_same_run(
        tmp_path / "sweep" / "runs" / "dqn-CartPole-v1-seed0", _reference(tmp_path, 0, steps, 500)
    )


def _gone(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError):
        return True
    return state in ("Z", "X")


def test_a_killed_driver_resumes_without_rerunning_a_finished_trial(tmp_path: Path) -> None:
    """SIGKILL to the driver and its local Ray once one trial has finished and the other has a
    checkpoint; ``--resume`` leaves the finished one alone and resumes the other from its
    checkpoint, and both equal the uninterrupted runs."""
    out = tmp_path / "sweep"
    steps = "3000"
    argv = ["sweep", "dqn", "CartPole-v1", "--seeds", "0-1", "--steps", steps, "--eval-every",
            "500", "--checkpoint-every", "500", "--max-concurrent", "1", "--set", FAST[0],
            "--out", str(out), "--no-progress"]  # fmt: skip
    driver = subprocess.Popen(
        [sys.executable, "-m", "rlverify", *argv],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    runs = [out / "runs" / f"dqn-CartPole-v1-seed{seed}" for seed in (0, 1)]
    try:
        deadline = time.monotonic() + 240
        while time.monotonic() < deadline and driver.poll() is None:
            done = [r for r in runs if (r / "summary.json").is_file()]
            started = [r for r in runs if r not in done and (r / CHECKPOINT).is_file()]
            if done and started:
                break
            time.sleep(0.2)
        assert driver.poll() is None, "the sweep ended before it could be killed"
        assert done and started, "no finished and no checkpointed trial within 240 s"
    finally:
        os.killpg(driver.pid, signal.SIGKILL)
        driver.wait(timeout=30)
    (finished,) = done
    (unfinished,) = started
    worker = json.loads((unfinished / "trial.json").read_text())["pid"]
    deadline = time.monotonic() + 60
    while not _gone(worker) and time.monotonic() < deadline:  # the worker dies with its raylet
        time.sleep(0.2)
    assert _gone(worker)
    assert not (unfinished / "summary.json").is_file()
    before = (finished / "summary.json").read_bytes()

    assert main([*argv, "--resume"]) == 0
    assert (finished / "summary.json").read_bytes() == before
    assert json.loads((finished / "trial.json").read_text())["starts"] == 1
    resumed = json.loads((unfinished / "trial.json").read_text())
    assert resumed["starts"] == 2
    assert 0 < resumed["started_at_steps"][1] < int(steps)
    for seed, folder in enumerate(runs):
        _assert_same_run(folder, _reference(tmp_path, seed, int(steps), 500))
    report = json.loads((out / "report.json").read_text())
    assert [run["seed"] for run in report["runs"]] == [0, 1]
    assert report["unfinished"] == []


def _ray_processes(root: Path) -> list[int]:
    """The processes of the Ray a sweep into ``root`` started, from the record its driver keeps."""
    from rlverify.sweep import leftovers

    record = json.loads((root / leftovers.RECORD).read_text())
    return [entry["pid"] for entry in record]


def test_rays_processes_end_with_a_driver_killed_with_kill_9(tmp_path: Path) -> None:
    """Ray's DashboardAgent and RuntimeEnvAgent outlived a ``kill -9`` of the driver by more than a
    minute; the driver's watchdog stops every process the driver's Ray started within seconds."""
    out = tmp_path / "sweep"
    argv = ["sweep", "dqn", "CartPole-v1", "--seeds", "0", "--steps", "20000", "--set", FAST[0],
            "--checkpoint-every", "500", "--out", str(out), "--no-progress"]  # fmt: skip
    driver = subprocess.Popen(
        [sys.executable, "-m", "rlverify", *argv],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    pids: list[int] = []
    try:
        deadline = time.monotonic() + 240
        checkpoint = out / "runs" / "dqn-CartPole-v1-seed0" / CHECKPOINT
        while time.monotonic() < deadline and driver.poll() is None and not checkpoint.is_file():
            time.sleep(0.2)
        assert checkpoint.is_file(), "the trial saved no checkpoint within 240 s"
        pids = _ray_processes(out)
        assert len(pids) >= 3  # the GCS, the raylet, its agents, the trial's worker
    finally:
        driver.kill()  # the driver alone, as `kill -9 PID` does; not its process group
        driver.wait(timeout=30)
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and not all(_gone(pid) for pid in pids):
        time.sleep(0.2)
    left = [pid for pid in pids if not _gone(pid)]
    for pid in left:  # never leave them running, also when the test fails
        os.kill(pid, signal.SIGKILL)
    assert left == []
