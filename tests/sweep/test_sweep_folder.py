"""A sweep owns its folder from the start: checked, locked and recorded before Ray starts.

Ray is not needed: a stand-in (``tests/sweep/fake_ray.py``) takes its place, and its ``ray.init``
stops the sweep there, so each test sees what the sweep did before Ray would have started.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import pytest

from rlverify.agents.runfolder import LOCK, holder
from rlverify.cli import main
from tests.sweep import fake_ray

_SWEEP = ("sweep", "dqn", "CartPole-v1", "--seeds", "0-1", "--no-progress")


def _one_line(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err
    return err.strip()


@pytest.mark.parametrize(
    ("argv", "match"),
    [
        (["--set", "gamma=2"], "--set gamma=2: DQNConfig.gamma must be"),
        (["--set", "hidden_sizes=0"], "--set hidden_sizes=0"),
        (["--set", "batch_size=100000000"], "--set batch_size=100000000"),
    ],
)
def test_bad_values_are_refused_before_ray_starts_and_leave_nothing(
    argv: list[str],
    match: str,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    """``sweep --set gamma=2`` used to start Ray for half a minute, fail every trial and leave a
    folder that refused the corrected command: now one line, at once, and no folder."""
    started = fake_ray.install(monkeypatch)
    out = tmp_path / "sweep"
    began = time.monotonic()
    code = main([*_SWEEP, "--out", str(out), *argv])
    elapsed = time.monotonic() - began
    assert code == 2
    assert match in _one_line(capsys)
    assert elapsed < 1.0
    assert started == []
    assert not out.exists()


def test_an_unknown_env_id_is_refused_before_ray_starts(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    started = fake_ray.install(monkeypatch)
    out = tmp_path / "sweep"
    code = main(["sweep", "dqn", "NoSuchEnv-v0", "--seeds", "0", "--out", str(out)])
    assert code == 2
    assert "cannot make environment 'NoSuchEnv-v0'" in _one_line(capsys)
    assert started == [] and not out.exists()


def test_sweep_json_is_written_and_the_folder_locked_before_ray_starts(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """When Ray starts, the folder already says whose sweep it is (sweep.json, written whole) and
    is locked; a driver killed while Ray starts leaves a sweep that ``--resume`` continues."""
    started = fake_ray.install(monkeypatch)
    out = tmp_path / "sweep"
    seen: dict[str, object] = {}

    def init(**kwargs: object) -> None:
        seen["sweep.json"] = json.loads((out / "sweep.json").read_text())
        seen["holder"] = holder(out)
        seen["files"] = sorted(p.name for p in out.iterdir())
        raise fake_ray.RayStarted

    monkeypatch.setattr(sys.modules["ray"], "init", init)
    with pytest.raises(fake_ray.RayStarted):
        main([*_SWEEP, "--out", str(out), "--steps", "50", "--set", "gamma=0.5"])
    assert started == []
    record = seen["sweep.json"]
    assert isinstance(record, dict)
    assert record["plan"]["overrides"] == ["gamma=0.5"] and record["plan"]["steps"] == 50
    assert record["starts"] == 1
    assert seen["holder"] is not None
    assert seen["files"] == [LOCK, "sweep.json"]
    assert holder(out) is None  # released when the sweep ended


_FIRST = """
import sys
from rlverify.cli import main
sys.exit(main(sys.argv[1:]))
"""


@pytest.mark.slow
def test_a_second_sweep_into_a_held_folder_is_refused_naming_the_first(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """Two sweeps into one --out (the second with another --set): the second used to run too,
    mixing seeds of two plans and leaving its own sweep.json. It is refused in one line naming the
    first's PID, before it reads, writes or starts anything."""
    out = tmp_path / "sweep"
    with subprocess.Popen(
        [sys.executable, "-c", fake_ray.install_script() + _FIRST, *_SWEEP, "--out", str(out)],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    ) as first:
        try:
            assert first.stdout is not None
            assert first.stdout.readline().strip() == "ray started"
            written = (out / "sweep.json").read_bytes()
            started = fake_ray.install(monkeypatch)
            code = main([*_SWEEP, "--out", str(out), "--set", "gamma=0.5"])
            line = _one_line(capsys)
            assert code == 2
            assert f"{str(out)!r} is in use by another sweep (PID {first.pid})" in line
            assert started == []
            assert (out / "sweep.json").read_bytes() == written
        finally:
            first.communicate(timeout=60)
    assert first.returncode == 0


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ('{"plan": {"pairs": [["dqn", "CartPole-v1"]], "see', "cannot read"),
        ('{"plan": {"pairs": [["dqn", "CartPole-v1"]], "seeds": "01", "steps": null, '
         '"eval_every": null, "overrides": []}}', "plan.seeds must be a list"),
        ('{"plan": {"pairs": [["dqn", "CartPole-v1"]], "seeds": [0, 1]}}', "no 'overrides'"),
        ('{"plan": {"pairs": [["dqn", "CartPole-v1"]], "seeds": [0, 1], "steps": null, '
         '"eval_every": null, "overrides": []}, "engine": "ray"}', "engine must be an object"),
        ('{"plan": {"pairs": [["dqn", "CartPole-v1"]], "seeds": [0, 1], "steps": null, '
         '"eval_every": null, "overrides": []}, "starts": "2"}', "starts is '2'"),
        ("[]", "does not hold a JSON object"),
    ],
    ids=["truncated", "seeds-a-string", "key-missing", "engine-a-string", "starts-a-string",
         "not-an-object"],
)  # fmt: skip
def test_resume_of_a_malformed_sweep_json_is_one_line(
    text: str,
    match: str,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    """``sweep --resume`` on a sweep.json a killed driver (or a hand) left truncated or mistyped:
    one line naming the file, before Ray starts (it used to be a traceback)."""
    started = fake_ray.install(monkeypatch)
    out = tmp_path / "sweep"
    out.mkdir()
    (out / "sweep.json").write_text(text)
    assert main([*_SWEEP, "--out", str(out), "--resume"]) == 2
    line = _one_line(capsys)
    assert repr(str(out / "sweep.json")) in line
    assert match in line
    assert started == []
    assert (out / "sweep.json").read_text() == text
