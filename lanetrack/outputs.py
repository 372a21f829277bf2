"""Output files that take their final name only when complete.

Writers put their bytes in a hidden temporary file next to the target and rename it at the end
(atomic on one filesystem), so a crash or a bad input never leaves a half file under the name a
user or a script is waiting for. `WriteBehind` is the thread the video and Rerun sinks write
from, so the frame loop does not wait for encoders.
"""

from __future__ import annotations

import os
import queue
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

WRITE_BEHIND_POLL_S = 0.05  # how soon a write-behind thread notices that its owner closed it


class OutputExistsError(FileExistsError):
    """The target exists and overwriting was not asked for."""


def check_target(path: Path, overwrite: bool) -> None:
    if path.exists() and not overwrite:
        raise OutputExistsError(f"output exists: {path} (use --overwrite to replace it)")


def temporary_path(path: Path) -> Path:
    """Hidden sibling of `path`, unique to this process."""
    return path.with_name(f".{path.stem}.{os.getpid()}.tmp{path.suffix}")


def partial_path(path: Path) -> Path:
    """Where an interrupted run leaves its (usable) partial output: `name.partial.ext`."""
    return path.with_name(f"{path.stem}.partial{path.suffix}")


def finish(tmp: Path, path: Path, exc_type: type[BaseException] | None, produced: int) -> Path | None:
    """Give a finished temporary file its name: final on success, `.partial` after Ctrl+C (if
    anything was produced), deleted otherwise. Returns where the output now is, if anywhere."""
    if exc_type is None:
        os.replace(tmp, path)
        return path
    if exc_type is KeyboardInterrupt and produced:
        target = partial_path(path)
        os.replace(tmp, target)
        return target
    tmp.unlink(missing_ok=True)
    return None


def write_text_output(path: Path, text: str, *, overwrite: bool) -> None:
    """Write a small text output (JSON report, calibration) the same way: checked, written to
    the temporary file, renamed when complete; a failed write leaves nothing."""
    check_target(path, overwrite)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = temporary_path(path)
    try:
        tmp.write_text(text, encoding="utf-8")
    except BaseException as exc:
        finish(tmp, path, type(exc), 0)
        raise
    finish(tmp, path, None, 1)


class WriteBehind:
    """A thread that hands queued items to `consume` in order, then calls `finish`, so a frame
    loop only pays for a queue put; the queue is bounded, so a slow writer slows the loop
    instead of filling memory. `close()` lets the thread finish the queue and joins it.

    The end is a flag the thread polls on a timeout, not a sentinel in the queue: after a
    Ctrl+C, `lanetrack process` was seen (1 run in 6) to leave its writer thread waiting for a
    sentinel already put while the main thread joined it; a polled flag cannot be missed.
    When `consume` or `finish` raises, `error` holds the first exception and the rest of the
    queue is drained unused; the owner reports it.
    """

    def __init__(self, consume: Callable[[Any], None], *, name: str, maxsize: int,
                 finish: Callable[[], None] | None = None) -> None:
        self.error: BaseException | None = None
        self._consume, self._finish = consume, finish
        self._queue: queue.Queue = queue.Queue(maxsize=maxsize)
        self._closing = threading.Event()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def put(self, item: Any) -> None:
        self._queue.put(item)

    def close(self) -> None:
        """Write what is queued, run `finish`, stop the thread (safe to call twice)."""
        self._closing.set()
        self._thread.join()

    def _run(self) -> None:
        while True:
            try:
                item = self._queue.get(timeout=WRITE_BEHIND_POLL_S)
            except queue.Empty:
                if self._closing.is_set():
                    break
                continue
            if self.error is None:
                try:
                    self._consume(item)
                except BaseException as exc:  # noqa: BLE001 - the owner reports it
                    self.error = exc
        if self._finish is not None:
            try:
                self._finish()
            except BaseException as exc:  # noqa: BLE001 - the owner reports it
                self.error = self.error or exc
