"""No file rlverify writes in a run or sweep folder is written through a link planted at its name.

Each test plants a symbolic link at one name, pointing at a "precious" file outside the folder,
runs the command that writes that name, and checks the precious file's bytes are as they were:
every file is written to a new temporary file under a random name and renamed over the link, and
the lock is opened without following links and never truncated.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import pytest

from rlverify.agents.commands import CHECKPOINT, CURVE, EVALUATIONS, METRICS, SUMMARY
from rlverify.agents.runfolder import LOCK
from rlverify.cli import main
from tests.sweep import fake_ray

PRECIOUS = b"precious bytes that no run may touch\n" * 100

_TRAIN = ("train", "dqn", "CartPole-v1", "--no-progress", "--set", "keep_best_every=None")


def _one_line_or_done(code: int, err: str) -> None:
    """The command either did its work or refused in one line (a planted lock is refused)."""
    assert code in (0, 2), err
    if code == 2:
        assert len(err.strip().splitlines()) == 1, err
    assert "Traceback" not in err


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A finished 30-step run, copied by each test that plants a link in it."""
    out = tmp_path_factory.mktemp("trained") / "run"
    assert main([*_TRAIN, "--steps", "30", "--out", str(out)]) == 0
    return out


@pytest.mark.parametrize(
    "name",
    [LOCK, "probe", CHECKPOINT, METRICS, EVALUATIONS, SUMMARY, CURVE],
)
def test_train_resume_never_writes_through_a_link(
    name: str, trained: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """``rlverify train --resume`` with a link at one of its files. ``probe`` is the folder
    check's file, which used to be ``.rlverify-probe.tmp-PID``: a name anyone could plant."""
    out = tmp_path / "run"
    shutil.copytree(trained, out)
    precious = tmp_path / "precious"
    if name in (CHECKPOINT, EVALUATIONS):  # read through the link on resume, written beside it
        shutil.move(out / name, precious)
    else:
        precious.write_bytes(PRECIOUS)
    before = precious.read_bytes()
    planted = out / (f".rlverify-probe.tmp-{os.getpid()}" if name == "probe" else name)
    planted.unlink(missing_ok=True)
    planted.symlink_to(precious)
    code = main([*_TRAIN, "--steps", "40", "--out", str(out), "--resume"])
    _one_line_or_done(code, capsys.readouterr().err)
    assert precious.read_bytes() == before
    if name == LOCK:
        assert code == 2  # refused: a lock that is a link was not written by rlverify
    else:
        assert code == 0
        assert not planted.is_symlink() or name == "probe"


def test_a_lock_that_is_a_link_is_refused_in_one_line(
    trained: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "run"
    shutil.copytree(trained, out)
    (tmp_path / "precious").write_bytes(PRECIOUS)
    (out / LOCK).unlink()
    (out / LOCK).symlink_to(tmp_path / "precious")
    assert main([*_TRAIN, "--steps", "40", "--out", str(out), "--resume"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err
    assert f"{str(out / LOCK)!r} is a symbolic link, not rlverify's lock" in err
    assert "remove it and run again" in err


def test_a_lock_hard_linked_to_another_file_is_refused(
    trained: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A hard link is no symbolic link, but writing the PID into it would write into the other
    file: refused too."""
    out = tmp_path / "run"
    shutil.copytree(trained, out)
    (tmp_path / "precious").write_bytes(PRECIOUS)
    (out / LOCK).unlink()
    os.link(tmp_path / "precious", out / LOCK)
    assert main([*_TRAIN, "--steps", "40", "--out", str(out), "--resume"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err
    assert "is not a plain file of its own" in err
    assert (tmp_path / "precious").read_bytes() == PRECIOUS


# -- sweep folders ------------------------------------------------------------------------------------


def _finished_sweep(root: Path, seeds: range) -> None:
    """A sweep folder whose runs are all finished (summary.json, metrics.csv, evaluations.csv)."""
    for seed in seeds:
        folder = root / "runs" / f"dqn-CartPole-v1-seed{seed}"
        folder.mkdir(parents=True)
        summary = {
            "algo": "dqn", "env_id": "CartPole-v1", "seed": seed, "total_timesteps": 1000,
            "eval_mean_return": 10.0 + seed, "eval_std_return": 1.0, "threshold": 475.0,
            "reached_threshold": False, "train_seconds": 1.0, "train_cpu_seconds": 1.0,
        }  # fmt: skip
        (folder / SUMMARY).write_text(json.dumps(summary))
        rows = "".join(f"{100 * e},{e},{e}.0,10,0.1,0.5,{e}\n" for e in range(1, 11))
        (folder / METRICS).write_text("step,episode,return,length,exploration,loss,time_s\n" + rows)
        (folder / EVALUATIONS).write_text(
            "step,train_seconds,train_cpu_seconds,mean_return,std_return\n"
        )


@pytest.mark.parametrize(
    "name", ["report.json", "report.md", "curves.png", "returns.png", "profile.png"]
)
def test_report_never_writes_through_a_link(
    name: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    root = tmp_path / "sweep"
    _finished_sweep(root, range(2))
    (tmp_path / "precious").write_bytes(PRECIOUS)
    (root / name).symlink_to(tmp_path / "precious")
    assert main(["report", str(root)]) == 0, capsys.readouterr().err
    assert (tmp_path / "precious").read_bytes() == PRECIOUS
    assert not (root / name).is_symlink()


def test_sweep_json_is_never_written_through_a_link(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """``sweep --resume`` of a finished sweep whose sweep.json is a link: it reads the plan
    through it, and writes its new record beside it (no Ray: every run is finished)."""
    started = fake_ray.install(monkeypatch)
    root = tmp_path / "sweep"
    _finished_sweep(root, range(2))
    plan = {"pairs": [["dqn", "CartPole-v1"]], "seeds": [0, 1], "steps": 1000,
            "eval_every": None, "overrides": []}  # fmt: skip
    precious = tmp_path / "precious.json"
    precious.write_text(json.dumps({"plan": plan, "starts": 1, "engine": {"nodes": []}}))
    before = precious.read_bytes()
    (root / "sweep.json").symlink_to(precious)
    code = main(["sweep", "dqn", "CartPole-v1", "--seeds", "0-1", "--steps", "1000", "--out",
                 str(root), "--resume", "--no-progress"])  # fmt: skip
    assert code == 0, capsys.readouterr().err
    assert started == []
    assert precious.read_bytes() == before
    assert not (root / "sweep.json").is_symlink()
    assert json.loads((root / "sweep.json").read_text())["starts"] == 2


def test_trial_json_is_never_written_through_a_link(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """What a trial writes in its run folder when it starts (where it runs, how often started)."""
    fake_ray.install(monkeypatch)
    from rlverify.sweep.trial import _record_start

    folder = tmp_path / "run"
    folder.mkdir()
    precious = tmp_path / "precious.json"
    precious.write_text(json.dumps({"starts": 1, "started_at_steps": [0]}))
    before = precious.read_bytes()
    (folder / "trial.json").symlink_to(precious)
    _record_start(folder)
    assert precious.read_bytes() == before
    assert json.loads((folder / "trial.json").read_text())["starts"] == 2


def test_files_copied_from_tunes_storage_never_go_through_a_link(tmp_path: Path) -> None:
    """A trial started again takes Tune's copy of its checkpoint into its run folder."""
    from rlverify.sweep.trial import _copy

    source, folder = tmp_path / "tune", tmp_path / "run"
    source.mkdir()
    folder.mkdir()
    (source / CHECKPOINT).write_bytes(b"Tune's copy")
    (tmp_path / "precious").write_bytes(PRECIOUS)
    (folder / CHECKPOINT).symlink_to(tmp_path / "precious")
    _copy((CHECKPOINT,), source, folder)
    assert (tmp_path / "precious").read_bytes() == PRECIOUS
    assert (folder / CHECKPOINT).read_bytes() == b"Tune's copy"
