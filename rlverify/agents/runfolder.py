"""A run folder that one run at a time writes, checked before training starts.

:class:`RunFolder` is what ``rlverify train`` holds while it runs:

- an exclusive lock (``fcntl.flock`` on ``.rlverify.lock``, which holds the owner's PID): a second run
  into the same folder refuses at once, in one line naming the folder and the PID. The OS drops the
  lock when the process ends, however it ends (``kill -9`` included), so a killed run never leaves
  the folder locked;
- a folder that can be written, found out before a single step is trained: ``--out`` naming a file,
  a path under a file, a read-only folder, a pseudo-filesystem path (``/proc/...``), a disk without
  room for the checkpoints, each a one-line :class:`~rlverify.errors.RunFolderError`;
- the temporary files that saves killed part-way left behind (``.checkpoint.pt.tmp-PID``), removed:
  with the lock held no other run can be writing them;
- :meth:`RunFolder.uninterrupted`: a block (a save) that SIGINT and SIGTERM cannot cut short. They are
  held until it ends, said so in one line, and then handed to the caller, which stops the run.

Where ``fcntl`` does not exist (Windows) the folder is checked and cleaned but not locked.
"""

from __future__ import annotations

import contextlib
import errno
import os
import re
import shutil
import signal
import sys
from collections.abc import Callable, Iterator
from pathlib import Path
from types import TracebackType
from typing import IO, Any

import torch

from rlverify.agents import _signals
from rlverify.agents.buffer import ReplayBuffer, transition_bytes
from rlverify.errors import RunFolderError, SaveError

fcntl: Any
try:
    import fcntl
except ImportError:  # pragma: no cover - Windows
    fcntl = None

LOCK = ".rlverify.lock"
"""The lock file in a run folder; it holds the PID of the run that has the folder."""

_TEMPORARY = re.compile(r"^\..+\.tmp-\d+$")
"""Names of the temporary files atomic writes use (``.NAME.tmp-PID``)."""


def _reason(error: OSError) -> str:
    return error.strerror or str(error) or type(error).__name__


def holder(path: str | os.PathLike[str]) -> int | None:
    """The PID written in ``path``'s lock file, if there is one (the folder's last or current owner)."""
    try:
        text = (Path(path) / LOCK).read_text().strip()
    except OSError:
        return None
    return int(text) if text.isdigit() else None


class RunFolder:
    """Hold ``path`` as the folder of one run: created if needed, checked, locked, cleaned.

    Use it as a context manager; the lock goes when the block ends (or the process does).

    Raises:
        RunFolderError: on entering, if the folder cannot be made or written, or another run holds it.
    """

    def __init__(self, path: str | os.PathLike[str], *, create: bool = True) -> None:
        self.path = Path(path)
        self.create = create
        self.removed: list[str] = []
        """Leftover temporary files removed on entering."""
        self._handle: IO[str] | None = None

    def __enter__(self) -> RunFolder:
        self._make()
        self._lock()
        try:
            self._probe()
            self._clean()
        except BaseException:
            self._unlock()
            raise
        return self

    def __exit__(
        self,
        kind: type[BaseException] | None,
        value: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        self._unlock()

    # -- entering

    def _make(self) -> None:
        path = self.path
        if path.exists() and not path.is_dir():
            raise RunFolderError(f"{str(path)!r} is a file, not a folder: choose another --out")
        if not self.create:
            return
        try:
            path.mkdir(parents=True, exist_ok=True)
        except OSError as error:
            for parent in path.parents:
                if parent.exists():
                    if not parent.is_dir():
                        raise RunFolderError(
                            f"cannot make the run folder {str(path)!r}: {str(parent)!r} is a file"
                        ) from None
                    break
            raise RunFolderError(
                f"cannot make the run folder {str(path)!r}: {_reason(error)}"
            ) from None

    def _lock(self) -> None:
        if fcntl is None:
            return
        lock = self.path / LOCK
        try:
            handle = open(lock, "a+")  # noqa: SIM115 - held open for as long as the lock
        except OSError as error:
            raise RunFolderError(
                f"cannot write in the run folder {str(self.path)!r}: {_reason(error)}"
            ) from None
        try:
            fcntl.flock(handle.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as error:
            handle.close()
            if error.errno not in (errno.EAGAIN, errno.EACCES, errno.EWOULDBLOCK):
                raise RunFolderError(
                    f"cannot lock the run folder {str(self.path)!r}: {_reason(error)}"
                ) from None
            pid = holder(self.path)
            who = f"PID {pid}" if pid is not None else "a process whose PID is not known"
            raise RunFolderError(
                f"{str(self.path)!r} is in use by another run ({who}); wait for it to end or "
                f"choose another --out"
            ) from None
        handle.seek(0)
        handle.truncate()
        handle.write(f"{os.getpid()}\n")
        handle.flush()
        self._handle = handle

    def _unlock(self) -> None:
        handle, self._handle = self._handle, None
        if handle is not None:
            with contextlib.suppress(OSError):
                handle.seek(0)
                handle.truncate()
            handle.close()  # closing the file releases the lock

    def _probe(self) -> None:
        """Write and remove a small file: a read-only folder or filesystem, or one that takes no
        files (a pseudo-filesystem), fails here rather than at the first checkpoint."""
        probe = self.path / f".rlverify-probe.tmp-{os.getpid()}"
        try:
            with open(probe, "wb") as handle:
                handle.write(b"rlverify")
                handle.flush()
                os.fsync(handle.fileno())
        except OSError as error:
            raise RunFolderError(
                f"cannot write in the run folder {str(self.path)!r}: {_reason(error)}"
            ) from None
        finally:
            with contextlib.suppress(OSError):
                probe.unlink()

    def _clean(self) -> None:
        for entry in self.path.iterdir():
            if _TEMPORARY.match(entry.name) and entry.is_file():
                with contextlib.suppress(OSError):
                    entry.unlink()
                    self.removed.append(entry.name)

    # -- while training

    def check_space(self, needed: int, what: str) -> None:
        """Refuse to start when the folder's disk has fewer than ``needed`` bytes free."""
        free = shutil.disk_usage(self.path).free
        if free < needed:
            raise RunFolderError(
                f"{str(self.path)!r} has {_megabytes(free)} free; this run needs about "
                f"{_megabytes(needed)} for {what}"
            )

    @contextlib.contextmanager
    def uninterrupted(self, on_signal: Callable[[int], None]) -> Iterator[None]:
        """Run the block (a save) with SIGINT and SIGTERM held: each one that arrives is passed to
        ``on_signal`` at once (to say so, and to stop the run), and nothing else happens to it."""
        with _signals.held_signals(on_hold=on_signal, deliver=False):
            yield


def checkpoint_bytes(agent: Any) -> int:
    """About how many bytes a checkpoint of ``agent`` takes at most: its replay buffer full, every
    network tensor, two Adam moments per trained parameter, and a megabyte for the rest."""
    buffer: ReplayBuffer = agent.buffer
    total: int = buffer.capacity * transition_bytes(buffer.observation_dim, buffer.action_shape)
    for value in vars(agent).values():
        if isinstance(value, torch.nn.Module):
            total += sum(t.numel() * t.element_size() for t in value.state_dict().values())
        elif isinstance(value, torch.optim.Optimizer):
            for group in value.param_groups:
                total += sum(2 * p.numel() * p.element_size() for p in group["params"])
    return total + 1_000_000


def _megabytes(n: int) -> str:
    return f"{n / 1e6:.1f} MB"


def write_text(path: str | os.PathLike[str], text: str) -> None:
    """Write ``text`` to ``path`` atomically (a temporary file renamed over it): a run killed
    while writing leaves the previous file whole. A failure is a one-line SaveError."""
    target = Path(path)
    temporary = target.with_name(f".{target.name}.tmp-{os.getpid()}")
    try:
        with open(temporary, "w", newline="") as handle:
            handle.write(text)
        os.replace(temporary, target)
    except OSError as error:
        raise SaveError(
            f"could not write {str(target)!r}: {_reason(error)}; the previous file is kept"
        ) from None
    finally:
        with contextlib.suppress(OSError):
            temporary.unlink()


def signal_name(signum: int) -> str:
    try:
        return signal.Signals(signum).name
    except ValueError:  # pragma: no cover - a signal Python has no name for
        return f"signal {signum}"


def say(line: str) -> None:
    """One line on stderr, flushed."""
    print(line, file=sys.stderr, flush=True)


__all__ = ["LOCK", "RunFolder", "checkpoint_bytes", "holder", "say", "signal_name", "write_text"]
