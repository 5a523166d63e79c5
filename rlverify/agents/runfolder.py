"""A run folder that one run at a time writes, checked before training starts.

:class:`RunFolder` is what ``rlverify train`` holds while it runs:

- an exclusive lock (``fcntl.flock`` on ``.rlverify.lock``, which holds the owner's PID): a second run
  into the same folder refuses at once, in one line naming the folder and the PID. The OS drops the
  lock when the process ends, however it ends (``kill -9`` included), so a killed run never leaves
  the folder locked. The lock file is opened with ``O_NOFOLLOW`` and never truncated: its PID is
  written over a fixed-width field. A lock that is a symbolic link, a hard link to another file or
  not a plain file is refused in one line (remove it and run again) rather than replaced: it was
  not written by rlverify, and whoever put it there may be writing in the folder still;
- a folder that can be written, found out before a single step is trained: ``--out`` naming a file,
  a path under a file, a read-only folder, a pseudo-filesystem path (``/proc/...``), a disk without
  room for the checkpoints, each a one-line :class:`~rlverify.errors.RunFolderError`;
- the temporary files that saves killed part-way left behind (``.checkpoint.pt.tmp-XXXX``), removed:
  with the lock held no other run can be writing them;
- :func:`replacing`, :func:`write_text`, :func:`write_bytes` and :func:`write_figure`: every file
  rlverify writes in a run or sweep folder is written to a new temporary file beside it (created
  with ``O_CREAT | O_EXCL | O_NOFOLLOW`` under a random name) and renamed over it. A link planted
  at the file's name is replaced, never written through, and a kill mid-write leaves the previous
  file whole;
- :meth:`RunFolder.uninterrupted`: a block (a save) that SIGINT, SIGTERM and SIGHUP cannot cut
  short. They are held until it ends, said so in one line, and then handed to the caller, which
  stops the run.

Where ``fcntl`` does not exist (Windows) the folder is checked and cleaned but not locked.
"""

from __future__ import annotations

import contextlib
import errno
import os
import re
import secrets
import shutil
import signal
import stat
import sys
from collections.abc import Callable, Iterator
from pathlib import Path
from types import TracebackType
from typing import Any, BinaryIO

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

_TEMPORARY = re.compile(r"^\..+\.tmp-[0-9a-f]+$")
"""Names of the temporary files atomic writes use (``.NAME.tmp-`` and random hexadecimal digits;
earlier versions put the PID there)."""

_NOFOLLOW = getattr(os, "O_NOFOLLOW", 0)
_CREATE = os.O_WRONLY | os.O_CREAT | os.O_EXCL | _NOFOLLOW | getattr(os, "O_BINARY", 0)
"""How a temporary file is opened: a new file or nothing; never a link's target."""

# os.replace takes the same dir_fd arguments as os.rename (one renameat), which is the one listed.
_DIRECTORY_FD = os.open in os.supports_dir_fd and os.rename in os.supports_dir_fd

_PID_WIDTH = 20
"""The lock holds its PID left-aligned in a field this wide (and a newline); a release writes blanks
over it. A fixed width lets the field be rewritten without truncating the file."""


def _reason(error: OSError) -> str:
    return error.strerror or str(error) or type(error).__name__


def holder(path: str | os.PathLike[str]) -> int | None:
    """The PID written in ``path``'s lock file, if there is one (the folder's current owner)."""
    try:
        descriptor = os.open(
            Path(path) / LOCK, os.O_RDONLY | _NOFOLLOW | getattr(os, "O_NONBLOCK", 0)
        )
    except OSError:
        return None
    try:
        text = os.read(descriptor, 4 * _PID_WIDTH).decode("ascii", "replace").strip()
    except OSError:
        return None
    finally:
        os.close(descriptor)
    return int(text) if text.isdigit() else None


class RunFolder:
    """Hold ``path`` as the folder of one run: created if needed, checked, locked, cleaned.

    Use it as a context manager; the lock goes when the block ends (or the process does).

    Raises:
        RunFolderError: on entering, if the folder cannot be made or written, or another run holds it.
    """

    def __init__(
        self, path: str | os.PathLike[str], *, create: bool = True, kind: str = "run"
    ) -> None:
        self.path = Path(path)
        self.create = create
        self.kind = kind
        """What the folder holds, in messages: ``"run"`` or ``"sweep"``."""
        self.removed: list[str] = []
        """Leftover temporary files removed on entering."""
        self._descriptor: int | None = None
        self._folder: int | None = None
        self._name = ""

    def __enter__(self) -> RunFolder:
        self._make()
        self._lock()
        try:
            self._probe()
            self._clean()
            self._hold()
        except BaseException:
            self._unlock()
            raise
        return self

    def _hold(self) -> None:
        """From here on, files written in the folder go into this folder (see :data:`_HELD`)."""
        if not _DIRECTORY_FD or fcntl is None:
            return
        flags = os.O_RDONLY | getattr(os, "O_DIRECTORY", 0)
        try:
            self._folder = os.open(self.path, flags)
        except OSError as error:
            raise RunFolderError(
                f"cannot use the {self.kind} folder {str(self.path)!r}: {_reason(error)}"
            ) from None
        self._name = os.path.abspath(self.path)
        _HELD[self._name] = self._folder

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
        try:
            is_file = path.exists() and not path.is_dir()
        except OSError as error:  # a name too long, a parent that cannot be searched
            raise RunFolderError(
                f"cannot use {str(path)!r} as the {self.kind} folder: {_reason(error)}"
            ) from None
        if is_file:
            raise RunFolderError(f"{str(path)!r} is a file, not a folder: choose another --out")
        if path.is_symlink() and not path.exists():
            raise RunFolderError(
                f"{str(path)!r} is a symbolic link to {os.readlink(path)!r}, which is not a folder "
                f"(it does not exist, or the link loops): choose another --out"
            )
        if not self.create:
            return
        try:
            path.mkdir(parents=True, exist_ok=True)
        except OSError as error:
            for parent in path.parents:
                if parent.exists():
                    if not parent.is_dir():
                        raise RunFolderError(
                            f"cannot make the {self.kind} folder {str(path)!r}: "
                            f"{str(parent)!r} is a file"
                        ) from None
                    break
            raise RunFolderError(
                f"cannot make the {self.kind} folder {str(path)!r}: {_reason(error)}"
            ) from None

    def _lock(self) -> None:
        if fcntl is None:
            return
        lock = self.path / LOCK
        flags = os.O_RDWR | os.O_CREAT | _NOFOLLOW | getattr(os, "O_NONBLOCK", 0)
        try:
            descriptor = os.open(lock, flags, 0o666)
        except OSError as error:
            if error.errno == errno.ELOOP or lock.is_symlink():
                raise RunFolderError(
                    f"{str(lock)!r} is a symbolic link, not rlverify's lock: rlverify never writes "
                    f"through a link; remove it and run again"
                ) from None
            if error.errno == errno.EISDIR:
                raise RunFolderError(
                    f"{str(lock)!r} is a directory, not rlverify's lock; remove it and run again"
                ) from None
            if os.path.lexists(lock):  # the folder takes files; its lock is what refuses
                raise RunFolderError(
                    f"cannot open {str(lock)!r}, the {self.kind} folder's lock: {_reason(error)}"
                ) from None
            raise RunFolderError(
                f"cannot write in the {self.kind} folder {str(self.path)!r}: {_reason(error)}"
            ) from None
        try:
            status = os.fstat(descriptor)
            if not stat.S_ISREG(status.st_mode) or status.st_nlink != 1:
                raise RunFolderError(
                    f"{str(lock)!r} is not a plain file of its own (a hard link to another file, or "
                    f"a device or pipe), not rlverify's lock; remove it and run again"
                )
            try:
                fcntl.flock(descriptor, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as error:
                if error.errno not in (errno.EAGAIN, errno.EACCES, errno.EWOULDBLOCK):
                    raise RunFolderError(
                        f"cannot lock the {self.kind} folder {str(self.path)!r}: {_reason(error)}"
                    ) from None
                pid = holder(self.path)
                who = f"PID {pid}" if pid is not None else "a process whose PID is not known"
                raise RunFolderError(
                    f"{str(self.path)!r} is in use by another {self.kind} ({who}); wait for it to "
                    f"end or choose another --out"
                ) from None
            self._write_pid(descriptor, str(os.getpid()))
        except BaseException:
            os.close(descriptor)  # closing the file releases the lock
            raise
        self._descriptor = descriptor

    @staticmethod
    def _write_pid(descriptor: int, text: str) -> None:
        """Write ``text`` over the lock's PID field, without truncating the file."""
        os.lseek(descriptor, 0, os.SEEK_SET)
        os.write(descriptor, f"{text:<{_PID_WIDTH}}\n".encode("ascii"))

    def _unlock(self) -> None:
        folder, self._folder = self._folder, None
        if folder is not None:
            if _HELD.get(self._name) == folder:
                del _HELD[self._name]
            os.close(folder)
        descriptor, self._descriptor = self._descriptor, None
        if descriptor is not None:
            with contextlib.suppress(OSError):
                self._write_pid(descriptor, "")
            os.close(descriptor)  # closing the file releases the lock

    def _probe(self) -> None:
        """Write and remove a small file: a read-only folder or filesystem, or one that takes no
        files (a pseudo-filesystem), fails here rather than at the first checkpoint. Its name is
        random and it is created new (``O_EXCL``), so a link planted in the folder is never
        written through."""
        try:
            descriptor, probe = _create_beside(self.path / ".rlverify-probe")
        except OSError as error:
            raise RunFolderError(
                f"cannot write in the {self.kind} folder {str(self.path)!r}: {_reason(error)}"
            ) from None
        try:
            os.write(descriptor, b"rlverify")
            os.fsync(descriptor)
        except OSError as error:
            raise RunFolderError(
                f"cannot write in the {self.kind} folder {str(self.path)!r}: {_reason(error)}"
            ) from None
        finally:
            os.close(descriptor)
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
        """Run the block (a save) with SIGINT, SIGTERM and SIGHUP held: each one that arrives is
        passed to ``on_signal`` at once (to say so, and to stop the run), and nothing else happens
        to it."""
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


def not_a_file(path: Path) -> str | None:
    """What is at ``path`` when it is not a plain file (links followed), in words for a message:
    ``"nothing"`` when nothing is there, ``"a directory"``, ``"a named pipe"``, ``"a device"``,
    ``"a link to nothing"`` and so on; None for a plain file. Opening a pipe to read blocks until
    someone writes, and a device such as ``/dev/zero`` never ends: neither is ever opened."""
    try:
        mode = path.stat().st_mode
    except FileNotFoundError:
        return "a link to nothing" if path.is_symlink() else "nothing"
    except OSError as error:
        return f"unreadable ({_reason(error)})"
    if stat.S_ISREG(mode):
        return None
    if stat.S_ISDIR(mode):
        return "a directory"
    if stat.S_ISFIFO(mode):
        return "a named pipe"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "a device"
    return "not a plain file"


def _megabytes(n: int) -> str:
    return f"{n / 1e6:.1f} MB"


_HELD: dict[str, int] = {}
"""The folders this process holds (absolute path as named: a descriptor of the folder opened when
it was taken). A file written there goes into that folder, wherever it has since been moved, never
into whatever now stands at its name (another folder, a link to one)."""


def _held(target: Path) -> int | None:
    return _HELD.get(os.path.abspath(target.parent)) if _DIRECTORY_FD else None


def _create_beside(target: Path) -> tuple[int, Path]:
    """Create a new, empty file beside ``target`` (``.NAME.tmp-`` and 16 random hexadecimal digits)
    and open it for writing: created here or not at all (``O_EXCL``), never through a link."""
    folder = _held(target)
    for _ in range(100):
        temporary = target.with_name(f".{target.name}.tmp-{secrets.token_hex(8)}")
        try:
            if folder is not None:
                return os.open(temporary.name, _CREATE, 0o666, dir_fd=folder), temporary
            return os.open(temporary, _CREATE, 0o666), temporary
        except FileExistsError:
            continue
    raise FileExistsError(errno.EEXIST, "no free temporary name", str(target))  # pragma: no cover


@contextlib.contextmanager
def replacing(path: str | os.PathLike[str]) -> Iterator[BinaryIO]:
    """A new file that takes ``path``'s place when the block ends: written under a random temporary
    name beside it, then renamed over it (``os.replace``).

    Whatever is at ``path`` (a file, a planted symbolic link) is replaced, never written through;
    a block that raises, or a process killed in it, leaves the previous file as it was. OSError
    propagates; the temporary file is removed.
    """
    target = Path(path)
    descriptor, temporary = _create_beside(target)
    folder = _held(target)
    replaced = False
    try:
        with os.fdopen(descriptor, "wb") as handle:
            yield handle
        if folder is not None:
            os.replace(temporary.name, target.name, src_dir_fd=folder, dst_dir_fd=folder)
        else:
            os.replace(temporary, target)
        replaced = True
    finally:
        if not replaced:
            with contextlib.suppress(OSError):
                if folder is not None:
                    os.unlink(temporary.name, dir_fd=folder)
                else:
                    temporary.unlink()


def write_bytes(path: str | os.PathLike[str], data: bytes) -> None:
    """Write ``data`` to ``path`` by :func:`replacing` it. A failure is a one-line SaveError."""
    try:
        with replacing(path) as handle:
            handle.write(data)
    except OSError as error:
        raise SaveError(
            f"could not write {str(path)!r}: {_reason(error)}; the previous file is kept"
        ) from None


def write_text(path: str | os.PathLike[str], text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` by :func:`replacing` it: a run killed while writing
    leaves the previous file whole. A failure is a one-line SaveError."""
    write_bytes(path, text.encode("utf-8"))


def write_figure(figure: Any, path: str | os.PathLike[str]) -> None:
    """Save a Matplotlib figure as PNG by :func:`replacing` ``path``. A failure is a one-line
    SaveError."""
    try:
        with replacing(path) as handle:
            figure.savefig(handle, format="png")
    except OSError as error:
        raise SaveError(
            f"could not write {str(path)!r}: {_reason(error)}; the previous file is kept"
        ) from None


def signal_name(signum: int) -> str:
    try:
        return signal.Signals(signum).name
    except ValueError:  # pragma: no cover - a signal Python has no name for
        return f"signal {signum}"


def say(line: str) -> None:
    """One line on stderr, flushed; nothing if stderr is gone (a closed terminal, SIGHUP)."""
    with contextlib.suppress(OSError, ValueError):
        print(line, file=sys.stderr, flush=True)


__all__ = [
    "LOCK",
    "RunFolder",
    "checkpoint_bytes",
    "holder",
    "not_a_file",
    "replacing",
    "say",
    "signal_name",
    "write_bytes",
    "write_figure",
    "write_text",
]
