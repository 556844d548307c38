"""SIGINT and SIGTERM end every command the same way: one line, exit 130 / 143, no traceback.

:func:`install` (called by ``twopoint.cli`` before the command is imported) makes SIGINT raise
KeyboardInterrupt and SIGTERM raise :class:`Terminated`, so every ``except BaseException`` cleanup
of a partial output runs; ``twopoint.app`` turns either into ``twopoint <command>: interrupted by
SIGINT`` (exit 130) or ``... terminated by SIGTERM`` (exit 143).

A step that must finish cleanly on a signal (train saving a resumable checkpoint) runs under
:func:`deferred`: there a signal is only recorded (:func:`received`), and the step stops at a
safe point of its own and raises :class:`Terminated` (or returns) itself; the exit status is
still 128 + the signal.

A signal that arrives while a module is being imported is raised once the import has finished
(it is sent again every :data:`RETRY_S` until then): raised inside an import, the exception can
unwind through an extension's C++ (torch's start-up calls back into Python through pybind11),
which aborts the process (``terminate called after throwing ... error_already_set``, exit -6).
"""

from __future__ import annotations

import os
import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from types import FrameType

HANDLED = (signal.SIGINT, signal.SIGTERM)
_received: list[int] = []
_deferred = 0
RETRY_S = 0.05
"""How soon a signal that arrived during an import is sent again (s)."""
_IMPORT_MACHINERY = ("<frozen importlib._bootstrap", "importlib/_bootstrap")


class Terminated(BaseException):
    """SIGTERM (or SIGINT under :func:`deferred`, re-raised by the step) as an exception."""

    def __init__(self, signum: int = signal.SIGTERM) -> None:
        super().__init__(f"terminated by {signal.Signals(signum).name}")
        self.signum = signum


def _importing(frame: FrameType | None) -> bool:
    """Whether ``frame`` (the interrupted one) runs inside an ``import``."""
    while frame is not None:
        if frame.f_code.co_filename.startswith(_IMPORT_MACHINERY):
            return True
        frame = frame.f_back
    return False


def _send_again(signum: int) -> None:
    timer = threading.Timer(RETRY_S, os.kill, (os.getpid(), signum))
    timer.daemon = True
    timer.start()


def _handler(signum: int, frame: FrameType | None) -> None:
    if signum not in _received:
        _received.append(signum)
    if _deferred:
        return
    if _importing(frame):
        _send_again(signum)
        return
    if signum == signal.SIGINT:
        raise KeyboardInterrupt
    raise Terminated(signum)


def install() -> None:
    """Route SIGINT and SIGTERM to :func:`_handler` (main thread only; idempotent)."""
    if threading.current_thread() is not threading.main_thread():
        return
    for s in HANDLED:
        signal.signal(s, _handler)


def received() -> int | None:
    """The first signal received in this process (None: none)."""
    return _received[0] if _received else None


@contextmanager
def deferred() -> Iterator[None]:
    """Within the block a SIGINT/SIGTERM is recorded, not raised: poll :func:`received`."""
    global _deferred
    _deferred += 1
    try:
        yield
    finally:
        _deferred -= 1


def exit_status(signum: int) -> int:
    """The shell's status of a command ended by ``signum``: 128 + its number (130, 143)."""
    return 128 + int(signum)


def describe(signum: int) -> str:
    """``interrupted by SIGINT`` / ``terminated by SIGTERM``."""
    name = signal.Signals(signum).name
    return f"interrupted by {name}" if signum == signal.SIGINT else f"terminated by {name}"
