"""The process that runs the user's function for ``rlverify check``, seen from the parent.

:class:`Child` starts :mod:`rlverify.testing._check_child` in a session of its own, relays what it
prints (as it comes, never after the check ends), and at the end kills its session, its process
group and every process that carries the check's marker in its environment: a helper the function
started, even in a session of its own, does not outlive the check. No read ever blocks: every pipe
is read with ``select`` and a timeout, so a grandchild that holds one open cannot keep the check
waiting.
"""

from __future__ import annotations

import codecs
import contextlib
import os
import secrets
import select
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from rlverify.testing._wire import MAX_MESSAGE, ProtocolError, frame, loads

__all__ = ["MARKER_ENV", "Child", "ChildEnded", "Relay", "Stop", "ended_message", "signal_name"]

MARKER_ENV = "RLVERIFY_CHECK_SESSION"
"""The variable that marks the child's environment, and so its helpers', to find them at the end
(a marker, not a secret: knowing it changes no verdict)."""


class Stop(BaseException):
    """Ends the check at once with a failure. Not an ``Exception``: neither the kit's runner nor
    Hypothesis takes it for one failing example to shrink (which would call the function again)."""

    def __init__(self, message: str) -> None:
        super().__init__(message)
        self.message = message


class ChildEnded(Exception):
    """The child exited (``code``) or ran past the time limit (``code`` is None) without a reply."""

    def __init__(self, code: int | None) -> None:
        super().__init__(code)
        self.code = code


def signal_name(number: int) -> str:
    try:
        return signal.Signals(number).name
    except ValueError:
        return f"signal {number}"


class Relay:
    """Relays what the child prints to one of this process's streams. Once the reader of that
    stream has gone (``| head``), it goes on reading, writing nothing, so that the child never
    blocks on a full pipe."""

    def __init__(self, sink: Callable[[], Any]) -> None:
        self.sink = sink
        self.decoder = codecs.getincrementaldecoder("utf-8")("replace")
        self.writing = True

    def feed(self, fd: int) -> None:
        """Relay what ``fd`` (non-blocking) holds now; at its end, mark it :attr:`closed`."""
        with contextlib.suppress(BlockingIOError, OSError):
            while chunk := os.read(fd, 65536):
                self.write(self.decoder.decode(chunk))
            self.closed = True

    closed = False
    """The pipe has ended (no process holds its other end): no longer waited on."""

    def write(self, text: str) -> None:
        if not self.writing or not text:
            return
        try:
            out = self.sink()
            out.write(text)
            out.flush()
        except BrokenPipeError:
            self.writing = False


class Child:
    """The process that runs the function, and the pipes to it."""

    def __init__(
        self, argv: list[str], time_limit: float, progress_every: float, *, counting: bool = True
    ) -> None:
        self.time_limit = time_limit
        self.counting = counting
        self.progress_every = progress_every
        self.marker = secrets.token_hex(16)
        self.calls = 0
        self.importing = True
        requests_read, self.requests = os.pipe()
        self.replies, replies_write = os.pipe()
        # The child imports this very rlverify, whatever the current directory holds.
        root = str(Path(__file__).resolve().parents[2])
        paths = [root, *filter(None, os.environ.get("PYTHONPATH", "").split(os.pathsep))]
        environment = {
            name: value
            for name, value in os.environ.items()
            if not name.startswith("RLVERIFY_CHECK")
        }
        environment |= {
            MARKER_ENV: self.marker,
            "PYTHONPATH": os.pathsep.join(paths),
            "PYTHONUNBUFFERED": "1",
        }
        try:
            self.process = subprocess.Popen(
                [
                    sys.executable,
                    "-m",
                    "rlverify.testing._check_child",
                    str(requests_read),
                    str(replies_write),
                    *argv,
                ],
                stdin=subprocess.DEVNULL,
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                pass_fds=(requests_read, replies_write),
                env=environment,
                start_new_session=True,  # Ctrl-C reaches this process only; it ends the session
            )
        finally:
            os.close(requests_read)
            os.close(replies_write)
        assert self.process.stdout is not None
        assert self.process.stderr is not None
        self.outputs = {
            self.process.stdout.fileno(): Relay(lambda: sys.stdout),
            self.process.stderr.fileno(): Relay(lambda: sys.stderr),
        }
        for fd in (self.replies, self.requests, *self.outputs):
            os.set_blocking(fd, False)
        self.buffer = bytearray()
        self.started = time.monotonic()
        self.last_progress = self.started
        self.ended = False

    # the time limit

    def left(self) -> float:
        return self.started + self.time_limit - time.monotonic()

    def _progress(self) -> None:
        now = time.monotonic()
        if now - self.last_progress < self.progress_every:
            return
        self.last_progress = now
        if self.importing:
            doing = "importing"
        else:
            doing = f"{self.calls} calls so far" if self.counting else "checking"
        self.outputs[self.process.stderr.fileno()].write(  # type: ignore[union-attr]
            f"rlverify check: {now - self.started:.0f} s, {doing} "
            f"(time limit {self.time_limit:g} s)\n"
        )

    # the pipes

    def _relay(self, fd: int) -> None:
        self.outputs[fd].feed(fd)

    def _wait(self) -> None:
        """Wait up to 0.1 s for the child: relay its output, take in its replies, send what is
        left of the request (:attr:`pending`)."""
        readable = [fd for fd, relay in self.outputs.items() if not relay.closed]
        if not self.replies_closed:
            readable.append(self.replies)
        if not readable and not self.pending:
            time.sleep(0.1)
            self._progress()
            return
        writable = [self.requests] if self.pending else []
        ready, can_write, _ = select.select(readable, writable, [], 0.1)
        for fd in ready:
            if fd == self.replies:
                with contextlib.suppress(BlockingIOError, OSError):
                    while chunk := os.read(fd, 1 << 20):
                        self.buffer += chunk
                        if len(self.buffer) > MAX_MESSAGE + 8:
                            raise ProtocolError("a reply over the limit")
                    self.replies_closed = True
            else:
                self._relay(fd)
        if can_write and self.pending:
            try:
                sent = os.write(self.requests, self.pending)
            except (BlockingIOError, BrokenPipeError):
                sent = 0
            self.pending = self.pending[sent:]
        self._progress()

    pending: bytes = b""
    replies_closed = False

    def _message(self) -> Any | None:
        if len(self.buffer) < 8:
            return None
        size = int.from_bytes(self.buffer[:8], "big")
        if size > MAX_MESSAGE:
            raise ProtocolError("a reply over the limit")
        if len(self.buffer) < 8 + size:
            return None
        body = bytes(self.buffer[8 : 8 + size])
        del self.buffer[: 8 + size]
        return loads(body)

    def exchange(self, request: Any | None) -> Any:
        """Send ``request`` (if any) and return the next reply. Raises :class:`ChildEnded` when
        the child exits without one or the time limit passes."""
        if request is not None:
            self.pending = frame(request)
        while True:
            message = self._message()
            if message is not None:
                return message
            if self.left() <= 0:
                raise ChildEnded(None)
            code = self.process.poll()
            if code is not None:
                # what it wrote before it exited is in the pipes already
                self._drain()
                message = self._message()
                if message is not None:
                    return message
                raise ChildEnded(code)
            self._wait()

    def _drain(self) -> None:
        for fd in self.outputs:
            self._relay(fd)
        with contextlib.suppress(BlockingIOError, OSError):
            while chunk := os.read(self.replies, 1 << 20):
                self.buffer += chunk
                if len(self.buffer) > MAX_MESSAGE + 8:
                    break

    # the end

    def end(self) -> int | None:
        """Kill the child, everything in its session and process group, and every process that
        carries its marker; relay what they printed before; close the pipes. The child's exit
        code (None if it was killed here)."""
        if self.ended:
            return self.process.returncode
        self.ended = True
        code = self.process.poll()
        for _ in range(20):
            if not self._kill_round():
                break
        self.process.wait()
        self._drain()
        for fd in (self.replies, self.requests):
            with contextlib.suppress(OSError):
                os.close(fd)
        assert self.process.stdout is not None
        assert self.process.stderr is not None
        self.process.stdout.close()
        self.process.stderr.close()
        return code

    def _kill_round(self) -> bool:
        """One sweep; whether it found a process to kill. The processes are found before the
        child is killed: its descendants are known by their parent until it dies."""
        found = _marked(self.process.pid, self.marker)
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(self.process.pid, signal.SIGKILL)
        with contextlib.suppress(ProcessLookupError, PermissionError):
            self.process.kill()
        for pid in found:
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.kill(pid, signal.SIGKILL)
        return bool(found)


def _marked(child: int, marker: str) -> list[int]:
    """The processes that descend from ``child``, share its session or process group, or carry
    the marker in their environment (Linux's ``/proc``; elsewhere none are found, and the kill of
    the process group is all)."""
    needle = f"{MARKER_ENV}={marker}".encode()
    me = os.getpid()
    try:
        entries = [int(entry) for entry in os.listdir("/proc") if entry.isdigit()]
    except OSError:
        return []
    parents: dict[int, int] = {}
    found: set[int] = set()
    for pid in entries:
        if pid in (me, child):
            continue
        try:
            fields = Path(f"/proc/{pid}/stat").read_text().rpartition(")")[2].split()
            state, parent, group, sid = fields[0], int(fields[1]), int(fields[2]), int(fields[3])
        except (OSError, ValueError, IndexError):
            continue
        if state == "Z":
            continue
        parents[pid] = parent
        if child in (group, sid):
            found.add(pid)
            continue
        try:
            environ = Path(f"/proc/{pid}/environ").read_bytes()
        except OSError:
            continue
        if needle in environ.split(b"\0"):
            found.add(pid)
    for pid in parents:
        ancestor, steps = parents.get(pid), 0
        while ancestor is not None and ancestor > 1 and steps < 64:
            if ancestor == child or ancestor in found:
                found.add(pid)
                break
            ancestor, steps = parents.get(ancestor), steps + 1
    return sorted(found)


def ended_message(target: str, code: int | None, time_limit: float) -> str:
    if code is None:
        return (
            f"the check of {target} did not finish within the time limit of {time_limit:g} s "
            f"(--time-limit); it was stopped"
        )
    how = f"was killed by {signal_name(-code)}" if code < 0 else f"exited with code {code}"
    return (
        f"the process running the check {how} while checking {target}, without a verdict: does "
        f"the function or its module call os._exit, or crash the interpreter?"
    )
