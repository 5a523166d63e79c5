"""Holding SIGINT, SIGTERM and SIGHUP while something must not be cut short, and Ctrl-C inside
``learn``.

Python runs signal handlers in the main thread only, between two bytecodes; these helpers do nothing
in another thread (where no handler can be set), so code that runs there keeps its usual behaviour.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Callable, Iterator
from types import FrameType
from typing import Any, Protocol

SIGNALS: tuple[signal.Signals, ...] = (signal.SIGINT, signal.SIGTERM) + (
    (signal.SIGHUP,) if hasattr(signal, "SIGHUP") else ()
)
"""The signals that stop a run: Ctrl-C, ``kill`` and a closed terminal (SIGHUP, where the OS has
it)."""


def in_main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


@contextlib.contextmanager
def held_signals(
    on_hold: Callable[[int], None] | None = None, *, deliver: bool = True
) -> Iterator[list[int]]:
    """Hold :data:`SIGNALS` (SIGINT, SIGTERM, SIGHUP) until the block ends, then (``deliver``) send the first one that
    arrived to the handler that was in place before (which may raise KeyboardInterrupt, or end the
    process); with ``deliver=False`` the caller deals with them.

    ``on_hold(signum)`` is called for each signal held (to say so in one line, say). The list the
    block receives fills with the signals held.
    """
    received: list[int] = []
    if not in_main_thread():
        yield received
        return

    def hold(signum: int, frame: FrameType | None) -> None:
        del frame
        received.append(signum)
        if on_hold is not None:
            on_hold(signum)

    previous: dict[int, Any] = {}
    try:
        for each in SIGNALS:
            previous[each] = signal.signal(each, hold)
        yield received
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)
        if received and deliver:
            signal.raise_signal(received[0])


class _Stoppable(Protocol):
    _taking_back: bool

    def request_stop(self) -> None: ...


class HeldInterrupt:
    """Ctrl-C while ``learn`` runs, where Python's own handler would raise KeyboardInterrupt
    wherever the program happens to be.

    The first Ctrl-C asks the agent to stop after the step in progress; ``learn`` then raises
    KeyboardInterrupt with the agent at that whole step. A second one raises at once (for an env that
    never returns), and the step in progress is taken back. Installed only in the main thread and only
    over Python's default handler: a program's own SIGINT handler (``rlverify train``'s) is left alone.
    """

    def __init__(self, agent: _Stoppable) -> None:
        self.agent = agent
        self.received = False
        self._previous: Any = None

    @classmethod
    def install(cls, agent: _Stoppable) -> HeldInterrupt | None:
        if (
            not in_main_thread()
            or signal.getsignal(signal.SIGINT) is not signal.default_int_handler
        ):
            return None
        held = cls(agent)
        held._previous = signal.signal(signal.SIGINT, held._handle)
        return held

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        del signum, frame
        if self.received and not self.agent._taking_back:
            raise KeyboardInterrupt
        self.received = True
        self.agent.request_stop()

    def uninstall(self) -> None:
        signal.signal(signal.SIGINT, self._previous)
