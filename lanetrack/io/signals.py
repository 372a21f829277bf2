"""Stop signals as one exception: SIGINT (Ctrl+C), SIGTERM (`kill`, `timeout`, a container stop)
and SIGHUP (a closed terminal) all raise `Interrupted`, a KeyboardInterrupt, so every sink that
keeps its partial output after Ctrl+C does the same after the others.

Only the first signal raises. Later ones (a second Ctrl+C while the encoder writes the end of the
partial file) are noted and dropped, so finalizing cannot be cut short; and `finalizing()` marks
code that must not be cut by the first one either (a sink giving its file a name): a signal that
arrives there is raised when the block ends.
"""

from __future__ import annotations

import os
import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from types import FrameType

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
SHELL_SIGNAL_BASE = 128  # a process ended by signal N exits 128 + N, as shells report it


class Interrupted(KeyboardInterrupt):
    """The run was asked to stop by `signum`."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


class _State:
    raised: Interrupted | None = None  # the first signal, once raised
    pending: int | None = None  # a signal that arrived inside finalizing()
    depth = 0  # nesting of finalizing()


_state = _State()


def _handle(signum: int, frame: FrameType | None) -> None:
    if _state.raised is not None:
        _note(f"already stopping ({signal.Signals(signum).name} ignored): finishing the output files\n")
        return
    if _state.depth:
        _state.pending = _state.pending or signum
        return
    _state.raised = Interrupted(signum)
    raise _state.raised


def _note(text: str) -> None:
    try:
        os.write(2, text.encode())
    except OSError:
        pass  # the terminal is gone (SIGHUP): nobody to tell


@contextmanager
def stop_on_signals() -> Iterator[None]:
    """Raise `Interrupted` on the stop signals while the block runs (main thread only), then put
    the previous handlers back. SIGHUP is left alone where it is ignored (`nohup`)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {}
    for signum in STOP_SIGNALS:
        current = signal.getsignal(signum)
        if signum == signal.SIGHUP and current == signal.SIG_IGN:
            continue
        previous[signum] = signal.signal(signum, _handle)
    _state.raised, _state.pending, _state.depth = None, None, 0
    try:
        yield
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)


@contextmanager
def finalizing() -> Iterator[None]:
    """Hold a stop signal until the block ends (a file being finalized is not cut in half)."""
    _state.depth += 1
    try:
        yield
    finally:
        _state.depth -= 1
    if not _state.depth and _state.pending is not None and _state.raised is None:
        signum, _state.pending = _state.pending, None
        _state.raised = Interrupted(signum)
        raise _state.raised


def _signal_of(exc: KeyboardInterrupt) -> int:
    """The stop signal behind `exc`: its own, else the one this run's handler raised (a library
    between the handler and the caller may re-raise it as a plain KeyboardInterrupt: Ray's
    `wait` does), else Ctrl+C."""
    if isinstance(exc, Interrupted):
        return exc.signum
    return _state.raised.signum if _state.raised is not None else signal.SIGINT


def exit_status(exc: KeyboardInterrupt) -> int:
    """The exit status of a run stopped by `exc`: 130 for Ctrl+C, 143 for SIGTERM, 129 for SIGHUP."""
    return SHELL_SIGNAL_BASE + _signal_of(exc)


def describe(exc: KeyboardInterrupt) -> str:
    """`interrupted` for Ctrl+C, `stopped by SIGTERM` for the others."""
    signum = _signal_of(exc)
    return "interrupted" if signum == signal.SIGINT else f"stopped by {signal.Signals(signum).name}"
