"""Ray's processes end with the sweep driver that started them, ``kill -9`` included.

A local Ray is started by the driver, and most of its processes end when the driver does; two of
them (``ray::DashboardAgent`` and ``ray::RuntimeEnvAgent``, children of the raylet) outlive a
driver killed with ``kill -9`` by a minute or more. So the driver writes the PIDs of every process
it started (with each one's start time, so that a PID the system has since given to another process
is never signalled) to ``DIR/.ray-processes.json``, and keeps a watchdog beside it: a small process
in a session of its own that waits for the driver's end (the end of a pipe only the driver holds)
and then stops every process still listed. The next sweep into the folder does the same before
it starts Ray, for a watchdog that was itself killed. A driver that ends normally shuts Ray down
and removes the record first, so the watchdog finds nothing to stop.

Linux only (``/proc``); elsewhere nothing is recorded and nothing is stopped.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

from rlverify.errors import SaveError

RECORD = ".ray-processes.json"
"""The sweep folder's list of the processes its driver started: ``[{"pid": .., "start": ..}]``."""

_PROC = Path("/proc")


def _stat(pid: int) -> tuple[int, int] | None:
    """``(parent PID, start time in clock ticks)`` of a live process, or None."""
    try:
        fields = (_PROC / str(pid) / "stat").read_text().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return None
    if fields[0] in ("Z", "X"):  # a zombie is gone already, only not yet reaped
        return None
    return int(fields[1]), int(fields[19])


def _is_rays(pid: int) -> bool:
    """Whether ``pid``'s command line is Ray's (a title ``ray::...``, or a program or script of
    the installed ``ray`` package: the raylet, the GCS, the dashboard's and log monitor's
    scripts): a record planted in the folder cannot make a sweep stop any other process."""
    try:
        arguments = (_PROC / str(pid) / "cmdline").read_bytes().split(b"\0")
    except OSError:
        return False
    return any(
        argument.startswith(b"ray::") or b"/site-packages/ray/" in argument
        for argument in arguments
    )


def descendants(pid: int) -> dict[int, int]:
    """Every live descendant of ``pid``, with its start time: ``{pid: start}``."""
    children: dict[int, list[tuple[int, int]]] = {}
    for entry in _PROC.iterdir() if _PROC.is_dir() else ():
        if entry.name.isdigit():
            info = _stat(int(entry.name))
            if info is not None:
                children.setdefault(info[0], []).append((int(entry.name), info[1]))
    found: dict[int, int] = {}
    todo = [pid]
    while todo:
        for child, start in children.get(todo.pop(), []):
            if child not in found:
                found[child] = start
                todo.append(child)
    return found


def record(root: Path, *, exclude: int | None = None) -> None:
    """Write the PIDs of the processes this process started (and theirs) to ``root``'s record."""
    from rlverify.agents.runfolder import write_text

    if not _PROC.is_dir():
        return
    started = descendants(os.getpid())
    if exclude is not None:
        started.pop(exclude, None)
    entries = [{"pid": pid, "start": start} for pid, start in sorted(started.items())]
    # Best effort: a record that cannot be written (a folder planted at its name, a full disk)
    # must not stop the sweep between Ray's start and its shutdown.
    with contextlib.suppress(SaveError):
        write_text(root / RECORD, json.dumps(entries) + "\n")


def _recorded(path: Path) -> list[tuple[int, int]]:
    try:
        entries = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return []
    if not isinstance(entries, list):
        return []
    return [
        (entry["pid"], entry["start"])
        for entry in entries
        if isinstance(entry, dict)
        and all(type(entry.get(key)) is int and entry[key] > 0 for key in ("pid", "start"))
    ]


def stop_recorded(root: Path, *, grace: float = 5.0) -> list[int]:
    """Stop every process in ``root``'s record that still runs with the start time recorded and
    a command line that names Ray (SIGTERM, then SIGKILL after ``grace`` seconds); remove the record. Returns the PIDs that were
    still running."""
    path = root / RECORD
    if path.is_symlink() or not path.is_file():  # a record rlverify did not write is not obeyed
        return []
    alive = [
        pid
        for pid, start in _recorded(path)
        if (_stat(pid) or (0, -1))[1] == start and _is_rays(pid)
    ]
    stopped = list(alive)
    for sig, wait in ((signal.SIGTERM, grace), (signal.SIGKILL, 1.0)):
        for pid in alive:
            with contextlib.suppress(OSError):
                os.kill(pid, sig)
        deadline = time.monotonic() + wait
        while alive and time.monotonic() < deadline:
            time.sleep(0.1)
            alive = [pid for pid in alive if _stat(pid) is not None]
        if not alive:
            break
    with contextlib.suppress(OSError):
        path.unlink()
    return stopped


@contextlib.contextmanager
def watched(root: Path) -> Iterator[Callable[[], None]]:
    """The block (the driver's Ray run) with a watchdog: should this process die in it, however
    it dies, the watchdog stops the processes recorded in ``root``. The block is handed a function
    that records the processes this one has started so far (the watchdog left out); call it after
    Ray starts and whenever it may have started more. On a normal end the record is removed
    before the watchdog is let go."""
    watchdog: subprocess.Popen[bytes] | None = None
    if _PROC.is_dir():
        watchdog = subprocess.Popen(
            [sys.executable, "-c", "import sys; from rlverify.sweep.leftovers import watch; "
             "watch(sys.argv[1])", str(root)],
            stdin=subprocess.PIPE,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            start_new_session=True,  # a kill of the driver's process group spares it
            close_fds=True,
        )  # fmt: skip
    exclude = watchdog.pid if watchdog is not None else None
    try:
        yield lambda: record(root, exclude=exclude)
    finally:
        with contextlib.suppress(OSError):
            (root / RECORD).unlink()
        if watchdog is not None:
            assert watchdog.stdin is not None
            watchdog.stdin.close()
            with contextlib.suppress(subprocess.TimeoutExpired):
                watchdog.wait(timeout=10)


def watch(root: str) -> None:
    """The watchdog: wait until the driver's end of stdin closes, then stop what it recorded."""
    with contextlib.suppress(OSError):
        while sys.stdin.buffer.read(4096):
            pass
    stop_recorded(Path(root))


__all__ = ["RECORD", "descendants", "record", "stop_recorded", "watch", "watched"]
