"""``rlverify train`` against hostile run folders, concurrent runs and signals at bad moments.

The subprocess tests never rely on timing: each runs ``rlverify`` in a child with a hook
(:mod:`tests.agents.hooked_child`) that announces the moment the test waits for and holds there
until the test has sent its signals.
"""

from __future__ import annotations

import errno
import functools
import json
import shlex
import shutil
import signal
import sys
import time
from collections import namedtuple
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import pytest
import torch

from rlverify.agents import DQN
from rlverify.agents.commands import CHECKPOINT, SUMMARY
from rlverify.agents.runfolder import LOCK
from rlverify.cli import main
from tests.agents.hooked_child import Child
from tests.helpers import NOT_A_FILE, put_not_a_file


def _run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def _one_line_error(code: int, err: str) -> str:
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    return lines[0]


# -- folders --------------------------------------------------------------------------------------


@pytest.mark.slow
def test_a_second_run_into_the_same_folder_is_refused_naming_the_first(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Two runs into one folder at once: the second refuses in one line with the first's PID and
    touches nothing; the first goes on and its run is whole."""
    first = Child(tmp_path, "slow-save", "train", "dqn", "CartPole-v1", "--out", "run",
                   "--no-progress")  # fmt: skip
    first.wait_for("training DQN on CartPole-v1 (seed 0) to step 60000 in run")
    code, _, err = _run(capsys, "train", "dqn", "CartPole-v1", "--seed", "1", "--out",
                        str(tmp_path / "run"), "--steps", "50", "--no-progress")  # fmt: skip
    line = _one_line_error(code, err)
    assert "'" + str(tmp_path / "run") + "' is in use by another run" in line
    assert f"PID {first.process.pid}" in line
    first.signal(signal.SIGTERM)
    first.wait_for("saving")
    code, lines = first.release()
    assert code == 128 + signal.SIGTERM, lines
    agent = DQN.load(tmp_path / "run" / CHECKPOINT)
    assert agent.seed == 0
    assert sorted(p.name for p in (tmp_path / "run").iterdir()) == sorted(
        [LOCK, CHECKPOINT, "metrics.csv", "evaluations.csv"]
    )


StoppedRun = Callable[[str], tuple[int, list[str], Path]]
"""The run into the given ``--out``: its exit code, its stderr lines and its run folder."""


@pytest.fixture(scope="module")
def stopped_before_learn(tmp_path_factory: pytest.TempPathFactory) -> StoppedRun:
    """``rlverify train`` runs sent SIGTERM between the start line and ``learn``'s first step, one
    per ``--out``: the tests of that stop and of the resume hint it prints read the same run, so
    each folder name is run once."""

    @functools.cache
    def run(out: str) -> tuple[int, list[str], Path]:
        where = tmp_path_factory.mktemp("stopped-before-learn")
        child = Child(where, "signal-before-learn", "train", "dqn", "CartPole-v1", "--out", out,
                       "--steps", "3000", "--no-progress")  # fmt: skip
        child.wait_for("signal 15")
        code, lines = child.release()
        return code, lines, where / out

    return run


@pytest.mark.slow
def test_a_signal_just_before_the_first_step_stops_the_run(
    stopped_before_learn: StoppedRun,
) -> None:
    """SIGTERM between the start line and ``learn``'s first step: the run stops at step 0 with a
    resumable checkpoint (it used to be forgotten, and the whole run trained on). The CI failure
    this reproduces: the concurrent-folder test's SIGTERM landed in that window."""
    code, lines, run = stopped_before_learn("my run")
    assert code == 128 + signal.SIGTERM, lines
    assert "SIGTERM at step 0 of 3000; checkpoint saved" in lines[-1], lines
    assert DQN.load(run / CHECKPOINT).num_timesteps == 0
    assert not (run / SUMMARY).exists()


@pytest.mark.parametrize("kind", ["file", "under-a-file", "proc"])
def test_an_unusable_out_is_refused_before_training(
    kind: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "file").write_text("x")
    out = {
        "file": tmp_path / "file",
        "under-a-file": tmp_path / "file" / "run",
        "proc": Path("/proc/rlverify-run"),
    }[kind]
    if kind == "proc" and not Path("/proc").is_dir():
        pytest.skip("needs /proc")
    started = time.monotonic()
    code, out_text, err = _run(capsys, "train", "dqn", "CartPole-v1", "--out", str(out))
    line = _one_line_error(code, err)
    assert "file" in line or "cannot make the run folder" in line
    assert "training" not in out_text
    assert time.monotonic() - started < 60  # refused up front, not after 60,000 steps


def test_a_disk_without_room_is_refused_before_training(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    usage = namedtuple("usage", "total used free")
    monkeypatch.setattr(shutil, "disk_usage", lambda path: usage(10**9, 10**9 - 10**5, 10**5))
    code, out_text, err = _run(capsys, "train", "dqn", "CartPole-v1", "--out", str(tmp_path / "r"))
    assert "has 0.1 MB free; this run needs about" in _one_line_error(code, err)
    assert "training" not in out_text
    assert not (tmp_path / "r" / CHECKPOINT).exists()


def test_a_failed_final_save_is_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    def full(obj: Any, f: Any, *args: Any, **kwargs: Any) -> None:
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(torch, "save", full)
    code, _, err = _run(capsys, "train", "dqn", "CartPole-v1", "--steps", "30", "--out",
                        str(tmp_path / "r"), "--no-progress")  # fmt: skip
    line = _one_line_error(code, err)
    assert "could not save the checkpoint" in line
    assert "No space left on device; none was written" in line


def test_a_full_disk_while_the_curve_is_written_is_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """The disk filling up between metrics.csv and learning_curve.png: one line naming the file
    (it was Matplotlib's traceback), the checkpoint kept, no temporary file left."""
    from matplotlib.figure import Figure

    def full(self: Any, target: Any, *args: Any, **kwargs: Any) -> None:
        if hasattr(target, "write"):  # part of a PNG, then the disk is full
            target.write(b"\x89PNG part")
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(Figure, "savefig", full)
    out = tmp_path / "r"
    code, _, err = _run(capsys, "train", "dqn", "CartPole-v1", "--steps", "30", "--out", str(out),
                        "--no-progress")  # fmt: skip
    line = _one_line_error(code, err)
    assert f"could not write {str(out / 'learning_curve.png')!r}: No space left on device" in line
    assert DQN.load(out / CHECKPOINT).num_timesteps == 30
    assert not [p for p in out.iterdir() if ".tmp-" in p.name]


def test_leftovers_of_a_killed_save_are_removed_on_resume(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "r"
    assert _run(capsys, "train", "dqn", "CartPole-v1", "--steps", "30", "--out", str(out),
                "--no-progress")[0] == 0  # fmt: skip
    (out / ".checkpoint.pt.tmp-99999").write_bytes(b"half a checkpoint")
    code, _, err = _run(capsys, "train", "dqn", "CartPole-v1", "--steps", "40", "--out", str(out),
                        "--resume", "--no-progress")  # fmt: skip
    assert code == 0, err
    assert not (out / ".checkpoint.pt.tmp-99999").exists()


@pytest.mark.parametrize("command", ["train", "evaluate"])
def test_a_seed_beyond_64_bits_is_one_line(
    command: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """2**64 does not fit a C integer: one line naming the range, not an OverflowError."""
    argv = ["train", "dqn", "CartPole-v1", "--out", str(tmp_path / "r")]
    if command == "evaluate":
        argv = ["evaluate", str(tmp_path / "r")]
    code, _, err = _run(capsys, *argv, "--seed", str(2**64))
    line = _one_line_error(code, err)
    assert "seed must be at most 2**32 - 1 = 4294967295" in line
    assert "got 18446744073709551616" in line
    assert not (tmp_path / "r").exists()


# -- resume never lets the file choose the env --------------------------------------------------------


def test_resume_compares_before_it_loads(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """--resume of a folder whose checkpoint names another env: refused from the file's fields,
    before any env is made from them."""
    out = tmp_path / "r"
    assert _run(capsys, "train", "dqn", "CartPole-v1", "--steps", "30", "--out", str(out),
                "--no-progress")[0] == 0  # fmt: skip
    document = torch.load(out / CHECKPOINT, weights_only=True)
    document["env_id"] = "this:CartPole-v1"
    torch.save(document, out / CHECKPOINT)
    made: list[str] = []
    monkeypatch.setattr("rlverify.agents.commands.make_env", lambda env_id: made.append(env_id))
    monkeypatch.delitem(sys.modules, "this", raising=False)
    code, _, err = _run(capsys, "train", "dqn", "CartPole-v1", "--out", str(out), "--resume")
    line = _one_line_error(code, err)
    assert "is a run of this:CartPole-v1 with seed 0, not CartPole-v1" in line
    assert made == []
    assert "this" not in sys.modules


# -- signals --------------------------------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize(
    ("first", "during_save"),
    [
        (signal.SIGINT, (signal.SIGINT,)),
        (signal.SIGTERM, (signal.SIGTERM,)),
        (signal.SIGINT, (signal.SIGINT, signal.SIGTERM, signal.SIGINT)),
        (signal.SIGHUP, (signal.SIGHUP,)),
        (signal.SIGHUP, (signal.SIGINT, signal.SIGHUP)),
    ],
    ids=["ctrl-c-twice", "sigterm-twice", "three-more", "sighup-twice", "sighup-then-more"],
)
def test_signals_during_the_save_wait_for_it(
    first: int, during_save: tuple[int, ...], tmp_path: Path
) -> None:
    """A signal stops the run; more signals while its checkpoint is written wait for the save,
    said in one line. The run exits with the first signal's code, the checkpoint loads, and no
    temporary file is left. SIGHUP (a closed terminal) is one of them: it used to end the process
    unsaved, without a line."""
    child = Child(tmp_path, "slow-save", "train", "dqn", "CartPole-v1", "--out", "run",
                   "--no-progress")  # fmt: skip
    child.wait_for("training DQN on CartPole-v1 (seed 0) to step 60000 in run")
    child.signal(first)
    child.wait_for("saving")
    child.signal(*during_save)
    code, lines = child.release()
    assert code == 128 + first, lines
    assert "Traceback" not in "\n".join(lines)
    assert len(lines) == 2, lines
    assert (
        lines[0]
        == f"rlverify train: {signal.Signals(during_save[0]).name} during a save; finishing it first"
    )
    assert "checkpoint saved; resume with: rlverify train dqn CartPole-v1" in lines[1]
    agent = DQN.load(tmp_path / "run" / CHECKPOINT)
    # Zero is a whole run too: on a loaded machine the signal can arrive between the start line and
    # the first step (seen once in a fast tier at load ~7), and the checkpoint then holds step 0.
    assert 0 <= agent.num_timesteps < 60_000
    assert not [p for p in (tmp_path / "run").iterdir() if ".tmp-" in p.name]


@pytest.mark.slow
@pytest.mark.parametrize("out", ["my run", "two\nlines", "it's $HOME; rm -rf x"])
def test_the_resume_hint_is_a_shell_command_that_gives_back_the_folder(
    out: str, stopped_before_learn: StoppedRun
) -> None:
    """The resume hint is quoted for a POSIX shell: split as a shell would, it gives back the
    command with the --out given, spaces, newlines and quotes included (it used to be pasted in
    as it was, and ran another command)."""
    code, lines, run = stopped_before_learn(out)
    assert code == 128 + signal.SIGTERM, lines
    err = "\n".join(lines)
    assert err.count("resume with: ") == 1, lines
    command = shlex.split(err.split("resume with: ")[1])
    assert command == [
        "rlverify", "train", "dqn", "CartPole-v1", "--seed", "0", "--out", out, "--resume",
    ]  # fmt: skip
    assert DQN.load(run / CHECKPOINT).num_timesteps == 0


@pytest.mark.slow
def test_a_second_ctrl_c_stops_a_stuck_step_and_saves_the_one_before(tmp_path: Path) -> None:
    """An env step that never returns: the first Ctrl-C cannot stop between steps; the second
    stops at once, the stuck step is taken back, and the run is saved at the step before."""
    child = Child(tmp_path, "stuck-env", "train", "dqn", "RlverifyStuck-v0", "--out", "run",
                   "--no-progress")  # fmt: skip
    child.wait_for("stuck")
    child.signal(signal.SIGINT, signal.SIGINT)
    code, lines = child.release()
    assert code == 128 + signal.SIGINT, lines
    assert len(lines) == 1, lines
    assert "SIGINT at step 299 of 100000; checkpoint saved" in lines[0]
    stuck_twin = gym.make("CartPole-v1")  # the stuck env is CartPole, stuck at one call only
    assert DQN.load(tmp_path / "run" / CHECKPOINT, env=stuck_twin).num_timesteps == 299


@pytest.mark.slow
def test_ctrl_c_while_starting_is_one_line(tmp_path: Path) -> None:
    child = Child(tmp_path, "slow-start", "train", "dqn", "CartPole-v1", "--out", "run")
    child.wait_for("starting")
    child.signal(signal.SIGINT, handled=False)  # Python's own handler, installed before the hook
    code, lines = child.release()
    assert code == 128 + signal.SIGINT
    assert lines == ["rlverify train: interrupted"]


@pytest.mark.slow
def test_ctrl_c_in_the_final_evaluation_writes_summary_json_without_it(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Ctrl-C while the trained run is evaluated: one line, the checkpoint of the last step, and a
    summary.json whose evaluation is null; --resume then only evaluates, ending as a whole run."""
    # Without keep-best, whose scoring at the last step would be the first evaluation to run.
    child = Child(tmp_path, "slow-evaluate", "train", "dqn", "CartPole-v1", "--steps", "60",
                   "--out", "run", "--no-progress", "--set", "keep_best_every=None")  # fmt: skip
    child.wait_for("evaluating")
    child.signal(signal.SIGINT)
    code, lines = child.release()
    assert code == 128 + signal.SIGINT
    assert len(lines) == 1, lines
    assert "interrupted during the final evaluation; the checkpoint of step 60 is saved" in lines[0]
    assert "summary.json is written without the evaluation" in lines[0]
    assert lines[0].endswith("evaluate with: rlverify evaluate run")
    summary = json.loads((tmp_path / "run" / SUMMARY).read_text())
    assert summary["total_timesteps"] == 60
    assert summary["eval_mean_return"] is None and summary["eval_interrupted"] is True
    assert DQN.load(tmp_path / "run" / CHECKPOINT).num_timesteps == 60
    code, _, err = _run(capsys, "train", "dqn", "CartPole-v1", "--steps", "60", "--out",
                        str(tmp_path / "run"), "--resume", "--no-progress",
                        "--set", "keep_best_every=None")  # fmt: skip
    assert code == 0, err
    summary = json.loads((tmp_path / "run" / SUMMARY).read_text())
    assert summary["eval_mean_return"] is not None and summary["eval_interrupted"] is False


# -- what stands where a file should be ---------------------------------------------------------------


@pytest.mark.parametrize("what", ["pipe", "folder", "dev-zero"])
def test_resume_names_a_checkpoint_that_is_not_a_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], what: str
) -> None:
    """A pipe, a folder or a link to /dev/zero at checkpoint.pt: --resume said 'no checkpoint.pt'
    (and a fresh run 'already holds a run; pass --resume'). It names what is there instead, and
    never opens it (a pipe would block, /dev/zero never end)."""
    out = tmp_path / "r"
    out.mkdir()
    put_not_a_file(out / CHECKPOINT, what)
    code, _, err = _run(capsys, "train", "dqn", "CartPole-v1", "--out", str(out), "--resume")
    line = _one_line_error(code, err)
    assert f"{str(out / CHECKPOINT)!r} is {NOT_A_FILE[what]}, not a checkpoint file" in line, line


def test_an_empty_out_is_refused_not_the_current_directory(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """``--out "$UNSET"`` trained into the current directory, among the user's own files."""
    monkeypatch.chdir(tmp_path)
    for argv in (("train", "dqn", "CartPole-v1", "--steps", "30"), ("report",),
                 ("sweep", "dqn", "CartPole-v1", "--seeds", "0"), ("evaluate",)):  # fmt: skip
        positional = argv[0] in ("report", "evaluate")
        with pytest.raises(SystemExit) as info:
            main([*argv, " "] if positional else [*argv, "--out", ""])
        assert info.value.code == 2
        err = capsys.readouterr().err
        assert "names no folder" in err, err
    assert list(tmp_path.iterdir()) == []
