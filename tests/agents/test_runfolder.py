"""The run folder on its own: one run at a time, checked before training, saves that finish."""

from __future__ import annotations

import errno
import os
import re
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from collections import namedtuple
from pathlib import Path
from typing import Any

import pytest
import torch

from rlverify.agents import DQN, DQNConfig, runfolder
from rlverify.agents.runfolder import LOCK, RunFolder, holder, write_text
from rlverify.errors import RunFolderError, SaveError


def _one_line(error: BaseException) -> str:
    message = str(error)
    assert "\n" not in message
    return message


# -- the lock ----------------------------------------------------------------------------------------


def test_a_second_holder_is_refused_naming_the_folder_and_the_pid(tmp_path: Path) -> None:
    with RunFolder(tmp_path / "run"):
        with pytest.raises(RunFolderError) as info:
            RunFolder(tmp_path / "run").__enter__()
        message = _one_line(info.value)
        assert repr(str(tmp_path / "run")) in message
        assert f"PID {os.getpid()}" in message
        assert holder(tmp_path / "run") == os.getpid()
    with RunFolder(tmp_path / "run"):  # released on leaving
        pass


_HOLD = textwrap.dedent(
    """
    import sys
    from rlverify.agents.runfolder import RunFolder
    with RunFolder(sys.argv[1]):
        print("held", flush=True)
        sys.stdin.read()
    """
)


@pytest.mark.slow
def test_another_process_holds_it_until_it_dies_even_by_kill_9(tmp_path: Path) -> None:
    """The OS releases the lock with the process, however it ends: kill -9 never leaves a run
    folder locked."""
    folder = tmp_path / "run"
    with subprocess.Popen(
        [sys.executable, "-c", _HOLD, str(folder)],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    ) as child:
        try:
            assert child.stdout is not None
            assert child.stdout.readline().strip() == "held"
            with pytest.raises(RunFolderError, match=rf"in use by another run \(PID {child.pid}\)"):
                RunFolder(folder).__enter__()
        finally:
            child.kill()
            child.wait(timeout=60)
    with RunFolder(folder):
        assert holder(folder) == os.getpid()


# -- folders that cannot be used -----------------------------------------------------------------


def test_out_naming_a_file_is_refused(tmp_path: Path) -> None:
    (tmp_path / "file").write_text("x")
    with pytest.raises(RunFolderError, match="is a file, not a folder") as info:
        RunFolder(tmp_path / "file").__enter__()
    _one_line(info.value)


def test_a_name_too_long_for_the_filesystem_is_refused(tmp_path: Path) -> None:
    """A 300-character --out: one line naming it, where Path.exists raised ENAMETOOLONG."""
    with pytest.raises(
        RunFolderError, match=r"cannot use '.*a{300}' as the run folder: File name too long"
    ) as info:
        RunFolder(tmp_path / ("a" * 300)).__enter__()
    _one_line(info.value)


def test_the_command_line_turns_what_the_system_refuses_into_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Where no command names the error itself, an OSError is still one line with its file."""
    from rlverify.cli import main

    assert main(["report", str(tmp_path / ("a" * 300))]) == 1
    err = capsys.readouterr().err
    assert err.startswith("rlverify report: error: [Errno 36] File name too long: ")
    assert err.count("\n") == 1


def test_a_path_under_a_file_is_refused_naming_the_file(tmp_path: Path) -> None:
    (tmp_path / "file").write_text("x")
    with pytest.raises(RunFolderError, match=r"'.*file' is a file") as info:
        RunFolder(tmp_path / "file" / "deeper" / "run").__enter__()
    _one_line(info.value)


@pytest.mark.parametrize("path", ["/proc/rlverify-run", "/proc/self", "/sys/kernel"])
def test_a_pseudo_filesystem_path_is_refused(path: str) -> None:
    if not Path(path).parent.exists():
        pytest.skip(f"{path} needs a Linux /proc and /sys")
    with pytest.raises(RunFolderError, match=r"cannot (make|write in) the run folder") as info:
        RunFolder(path).__enter__()
    _one_line(info.value)


def test_a_read_only_folder_is_refused(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """chmod cannot stop root, who runs the tests on some machines: the refusal of the write is
    simulated there, and real elsewhere."""
    folder = tmp_path / "ro"
    folder.mkdir()
    if os.geteuid() != 0:
        folder.chmod(0o555)
    else:
        real_open = os.open

        def read_only(file: Any, flags: int, *args: Any, **kwargs: Any) -> Any:
            if str(file).startswith(str(folder)) and flags & (os.O_WRONLY | os.O_RDWR):
                raise PermissionError(errno.EACCES, "Permission denied", str(file))
            return real_open(file, flags, *args, **kwargs)

        monkeypatch.setattr(os, "open", read_only)
    try:
        with pytest.raises(
            RunFolderError, match=r"cannot write in the run folder .*denied"
        ) as info:
            RunFolder(folder).__enter__()
        _one_line(info.value)
    finally:
        folder.chmod(0o755)


def test_a_full_disk_is_refused_before_training(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    usage = namedtuple("usage", "total used free")
    monkeypatch.setattr(shutil, "disk_usage", lambda path: usage(10**9, 10**9 - 4000, 4000))
    with RunFolder(tmp_path / "run") as folder:
        with pytest.raises(
            RunFolderError,
            match=r"has 0.0 MB free; this run needs about 2.0 MB for its checkpoints",
        ):
            folder.check_space(2_000_000, "its checkpoints")
        folder.check_space(1000, "its checkpoints")


def test_a_failed_save_is_one_line_and_keeps_the_previous_checkpoint(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, tiny_dqn: DQNConfig
) -> None:
    """The disk filling up during a save: one SaveError line (an OSError too), the previous
    checkpoint whole, no temporary file left."""
    agent = DQN("CartPole-v1", tiny_dqn, seed=0)
    agent.save(tmp_path / "c.pt")

    def full(obj: Any, f: Any, *args: Any, **kwargs: Any) -> None:
        f.write(b"part")  # the temporary file it was given
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(torch, "save", full)
    with pytest.raises(SaveError, match="No space left on device; the previous checkpoint is kept"):
        agent.learn(150).save(tmp_path / "c.pt")
    with pytest.raises(OSError, match="could not save"):
        agent.save(tmp_path / "c.pt")
    monkeypatch.undo()
    assert DQN.load(tmp_path / "c.pt").num_timesteps == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.pt"]


# -- leftovers of killed saves ---------------------------------------------------------------------


def test_leftover_temporary_files_are_removed_and_nothing_else(tmp_path: Path) -> None:
    folder = tmp_path / "run"
    folder.mkdir()
    for name in (".checkpoint.pt.tmp-4242", ".metrics.csv.tmp-17", "checkpoint.pt", "notes.tmp-1"):
        (folder / name).write_text("x")
    with RunFolder(folder) as held:
        assert sorted(held.removed) == [".checkpoint.pt.tmp-4242", ".metrics.csv.tmp-17"]
    assert sorted(p.name for p in folder.iterdir()) == sorted(
        [LOCK, "checkpoint.pt", "notes.tmp-1"]
    )


@pytest.mark.slow
def test_kill_9_during_saves_keeps_a_whole_checkpoint_and_the_leftover_goes(
    tmp_path: Path, tiny_dqn: DQNConfig
) -> None:
    """A process saving over and over, killed with SIGKILL: the checkpoint it leaves loads (the
    previous or the new one, never a mix), and the next holder removes the temporary file."""
    folder = tmp_path / "run"
    folder.mkdir()
    DQN("CartPole-v1", tiny_dqn, seed=0).save(folder / "checkpoint.pt")
    script = textwrap.dedent(
        f"""
        import sys, torch
        from rlverify.agents import DQN
        agent = DQN.load({str(folder / "checkpoint.pt")!r})
        print("saving", flush=True)
        while True:
            agent.save({str(folder / "checkpoint.pt")!r})
        """
    )
    for _ in range(5):  # until a kill lands inside a save (the temporary file is there after it)
        with subprocess.Popen(
            [sys.executable, "-c", script], stdout=subprocess.PIPE, text=True
        ) as child:
            assert child.stdout is not None
            assert child.stdout.readline().strip() == "saving"
            # Temporary names are random (.checkpoint.pt.tmp-XXXX): the leftover is found by glob.
            deadline = time.monotonic() + 30
            while not _temporaries(folder) and time.monotonic() < deadline:
                pass
            child.send_signal(signal.SIGKILL)
            child.wait(timeout=60)
        assert DQN.load(folder / "checkpoint.pt").num_timesteps == 0
        leftovers = _temporaries(folder)
        if leftovers:
            break
    assert len(leftovers) == 1
    (leftover,) = leftovers
    with RunFolder(folder) as held:
        assert held.removed == [leftover.name]
    assert not leftover.exists()


def _temporaries(folder: Path) -> list[Path]:
    return list(folder.glob(".checkpoint.pt.tmp-*"))


# -- saves that signals cannot cut short ----------------------------------------------------------


@pytest.mark.parametrize(
    "signals",
    [[signal.SIGINT], [signal.SIGINT, signal.SIGINT], [signal.SIGTERM, signal.SIGTERM]],
    ids=["ctrl-c", "ctrl-c-twice", "sigterm-twice"],
)
def test_signals_during_a_save_wait_for_it(tmp_path: Path, signals: list[int]) -> None:
    """Ctrl-C (once or twice) or SIGTERM twice during the block: it finishes, each signal is
    reported to the caller as it comes, none raises or ends the process, and the handlers are back
    as they were afterwards."""
    seen: list[int] = []
    with RunFolder(tmp_path / "run") as folder, folder.uninterrupted(seen.append):
        for signum in signals:
            signal.raise_signal(signum)
        write_text(tmp_path / "run" / "file.txt", "whole")
    assert seen == signals
    assert (tmp_path / "run" / "file.txt").read_text() == "whole"
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL


def test_write_text_is_atomic(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    target = tmp_path / "summary.json"
    write_text(target, "old")

    def broken(source: Any, destination: Any) -> None:
        raise OSError(errno.EROFS, "Read-only file system")

    monkeypatch.setattr(os, "replace", broken)
    with pytest.raises(SaveError, match="Read-only file system; the previous file is kept"):
        write_text(target, "new")
    monkeypatch.undo()
    assert target.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["summary.json"]


def test_temporary_names_are_random(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The temporary file of a write is not ``.NAME.tmp-PID``, a name anyone could plant a link
    at before the write: 16 random hexadecimal digits, new at every write."""
    renamed: list[str] = []
    real_replace = os.replace

    def replace(source: Any, destination: Any) -> None:
        renamed.append(Path(source).name)
        real_replace(source, destination)

    monkeypatch.setattr(os, "replace", replace)
    write_text(tmp_path / "summary.json", "one")
    write_text(tmp_path / "summary.json", "two")
    assert len(renamed) == 2 and renamed[0] != renamed[1]
    assert all(re.fullmatch(r"\.summary\.json\.tmp-[0-9a-f]{16}", name) for name in renamed)
    assert (tmp_path / "summary.json").read_text() == "two"


def test_without_fcntl_the_folder_is_checked_but_not_locked(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Where the OS has no fcntl (Windows) the lock is skipped; the checks still run."""
    monkeypatch.setattr(runfolder, "fcntl", None)
    with RunFolder(tmp_path / "run"), RunFolder(tmp_path / "run"):
        pass
    (tmp_path / "file").write_text("x")
    with pytest.raises(RunFolderError, match="is a file"):
        RunFolder(tmp_path / "file").__enter__()


# -- links and folders where they do not belong --------------------------------------------------------


@pytest.mark.parametrize("target", ["nowhere", "loop"])
def test_a_folder_that_is_a_link_to_no_folder_is_named(tmp_path: Path, target: str) -> None:
    """``--out`` a dangling or looping link was 'cannot make the run folder: File exists'."""
    (tmp_path / "out").symlink_to(tmp_path / target if target == "nowhere" else "out")
    with pytest.raises(RunFolderError) as info:
        RunFolder(tmp_path / "out").__enter__()
    assert "is a symbolic link to" in _one_line(info.value)
    assert not (tmp_path / "nowhere").exists()


def test_a_lock_that_is_a_folder_is_named(tmp_path: Path) -> None:
    """It was 'cannot write in the run folder: Is a directory', naming the folder, not the lock."""
    (tmp_path / "run" / LOCK).mkdir(parents=True)
    with pytest.raises(RunFolderError) as info:
        RunFolder(tmp_path / "run").__enter__()
    assert f"{str(tmp_path / 'run' / LOCK)!r} is a directory" in _one_line(info.value)


def test_a_held_folder_swapped_for_a_link_is_still_the_one_written(tmp_path: Path) -> None:
    """The run folder moved away mid-run and a link to another folder put at its name: a save
    wrote checkpoint.pt and metrics.csv through the link, into the other folder. Files go into the
    folder the run holds, wherever it is now."""
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    with RunFolder(tmp_path / "run"):
        (tmp_path / "run").rename(tmp_path / "moved")
        (tmp_path / "run").symlink_to(elsewhere)
        write_text(tmp_path / "run" / "metrics.csv", "step\n")
        with runfolder.replacing(tmp_path / "run" / "checkpoint.pt") as handle:
            handle.write(b"weights")
    assert list(elsewhere.iterdir()) == []
    assert (tmp_path / "moved" / "metrics.csv").read_text() == "step\n"
    assert (tmp_path / "moved" / "checkpoint.pt").read_bytes() == b"weights"


@pytest.mark.skipif(shutil.which("chattr") is None, reason="needs chattr")
def test_a_lock_that_cannot_be_opened_is_named(tmp_path: Path) -> None:
    """An immutable lock (``chattr +i``: root cannot write it either) was 'cannot write in the run
    folder', naming the folder, whose files are writable."""
    lock = tmp_path / "run" / LOCK
    lock.parent.mkdir()
    lock.touch()
    if subprocess.run(["chattr", "+i", str(lock)], capture_output=True).returncode != 0:
        pytest.skip("the filesystem takes no immutable flag")
    try:
        with pytest.raises(RunFolderError) as info:
            RunFolder(tmp_path / "run").__enter__()
        assert f"cannot open {str(lock)!r}, the run folder's lock" in _one_line(info.value)
    finally:
        subprocess.run(["chattr", "-i", str(lock)], check=True)
