"""Output files that take their final name only when complete.

Writers put their bytes in a hidden temporary file next to the target and rename it at the end
(atomic on one filesystem), so a crash or a bad input never leaves a half file under the name a
user or a script is waiting for. An `OutputFile` claims its target up front: the path is
checked (a file name in a folder that can be written, not an existing file unless overwriting),
an exclusive lock (`.NAME.lock`, an `flock`, so it dies with its process) keeps a second run off
the same target, and temporary files that a killed run left for this target are removed. Every
OS error becomes an `OutputError` naming the file and the OS's reason. `WriteBehind` is the
thread the video and Rerun sinks write from, so the frame loop does not wait for encoders.
"""

from __future__ import annotations

import fcntl
import logging
import os
import queue
import re
import threading
import weakref
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from lanetrack.errors import LanetrackError
from lanetrack.io.signals import finalizing

WRITE_BEHIND_POLL_S = 0.05  # how soon a write-behind thread notices that its owner closed it
# items a write-behind thread may lag its producer: enough to ride out an encoder's or a viewer's
# hiccup, few enough (frames) to bound memory
WRITE_BEHIND_FRAMES = 8

logger = logging.getLogger(__name__)


class OutputError(LanetrackError, RuntimeError):
    """An output that cannot be written; the message names the file and the reason."""


class OutputExistsError(LanetrackError, FileExistsError):
    """The target exists and overwriting was not asked for."""


def os_reason(exc: OSError) -> str:
    """The OS's own words for an error (`No space left on device`), without the errno noise."""
    return exc.strerror or str(exc)


def write_error(path: Path, exc: OSError) -> OutputError:
    return OutputError(f"cannot write {path}: {os_reason(exc)}")


def check_target(path: Path, overwrite: bool) -> None:
    """Refuse a target that is a folder, exists (unless `overwrite`) or lies in a folder that
    cannot be created or written."""
    if path.is_dir():
        raise OutputError(f"output is a folder: {path} (give a file name inside it)")
    if path.exists() and not overwrite:
        raise OutputExistsError(f"output exists: {path} (use --overwrite to replace it)")
    folder = path.parent
    while not folder.exists():  # the nearest folder that exists is where one gets created
        folder = folder.parent
    if not folder.is_dir():
        raise OutputError(f"cannot write {path}: {folder} is not a folder")
    if not os.access(folder, os.W_OK | os.X_OK):
        reason = "read-only file system" if _read_only(folder) else "permission denied"
        raise OutputError(f"cannot write {path}: {folder} is not writable ({reason})")


def _read_only(folder: Path) -> bool:
    return bool(os.statvfs(folder).f_flag & os.ST_RDONLY)


def check_distinct(outputs: Mapping[str, Path | None], inputs: Mapping[str, Path | None]) -> None:
    """Refuse a run whose outputs overwrite one of its inputs or each other (two writers would
    share one temporary file). Keys name the options, e.g. `{"-o": ..., "--telemetry": ...}`; the
    inputs' keys say what each is ("the input", "the calibration (--calibration)")."""
    seen: dict[Path, str] = {}
    sources = {Path(path).resolve(): name for name, path in inputs.items() if path is not None}
    for name, path in outputs.items():
        if path is None:
            continue
        resolved = Path(path).resolve()
        if resolved in sources:
            raise OutputError(f"{name} {path} is {sources[resolved]}: choose another file")
        if resolved in seen:
            raise OutputError(f"{name} and {seen[resolved]} are the same file ({path}): give each its own")
        seen[resolved] = name


def temporary_path(path: Path) -> Path:
    """Hidden sibling of `path`, unique to this process."""
    return path.with_name(f".{path.stem}.{os.getpid()}.tmp{path.suffix}")


def lock_path(path: Path) -> Path:
    return path.with_name(f".{path.name}.lock")


def partial_path(path: Path) -> Path:
    """Where an interrupted run leaves its (usable) partial output: `name.partial.ext`."""
    return path.with_name(f"{path.stem}.partial{path.suffix}")


def stale_temporaries(path: Path) -> list[Path]:
    """Temporary files of other processes for `path` (only meaningful while holding its lock:
    then their writers are gone)."""
    pattern = re.compile(rf"\.{re.escape(path.stem)}\.(\d+)\.tmp{re.escape(path.suffix)}")
    if not path.parent.is_dir():
        return []
    return sorted(candidate for candidate in path.parent.iterdir()
                  if (match := pattern.fullmatch(candidate.name)) and int(match[1]) != os.getpid())


def finish(tmp: Path, path: Path, exc_type: type[BaseException] | None, produced: int) -> Path | None:
    """Give a finished temporary file its name: final on success, `.partial` after an interruption
    (Ctrl+C or a stop signal, if anything was produced), deleted otherwise. Returns where the
    output now is, if anywhere."""
    if exc_type is None:
        target: Path | None = path
    elif issubclass(exc_type, KeyboardInterrupt) and produced:
        target = partial_path(path)
    else:
        target = None
    if target is None:
        tmp.unlink(missing_ok=True)
        return None
    try:
        os.replace(tmp, target)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise write_error(target, exc) from None
    return target


class OutputFile:
    """One output of a run, claimed when built: checked, its folder made, locked against other
    runs, leftovers of killed runs removed. Write to `tmp`; `finish` names the result and
    releases the lock."""

    def __init__(self, path: Path | str, *, overwrite: bool) -> None:
        self.path = Path(path)
        check_target(self.path, overwrite)
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise OutputError(f"cannot create the folder of {self.path}: {os_reason(exc)}") from None
        # released by `finish`, or when the claim is dropped unused (a later output of the run was
        # refused) or the interpreter exits, so no lock file outlives its run
        self._release = weakref.finalize(self, _unlock, _lock(self.path), lock_path(self.path))
        self.tmp = temporary_path(self.path)
        for leftover in stale_temporaries(self.path):
            try:
                leftover.unlink()
                logger.warning("removed %s, left by a run that was killed while writing %s", leftover, self.path)
            except OSError as exc:
                logger.warning("a killed run left %s, which cannot be removed: %s", leftover, os_reason(exc))
        self.final_path: Path | None = None

    def finish(self, exc_type: type[BaseException] | None, produced: int) -> Path | None:
        try:
            self.final_path = finish(self.tmp, self.path, exc_type, produced)
        finally:
            self.release()
        return self.final_path

    def close(self, close: Callable[[], None], exc_type: type[BaseException] | None, produced: int) -> Path | None:
        """`close()` the writer of `tmp` (its last buffered bytes), then `finish`, safe from a
        second signal: a failed close keeps nothing, and raises when the run itself was clean."""
        with finalizing():
            try:
                close()
            except OSError as error:  # the last buffered bytes did not fit
                self.finish(type(error), 0)
                if exc_type is None:
                    raise write_error(self.path, error) from None
                return None
            return self.finish(exc_type, produced)

    def release(self) -> None:
        """Give up the claim (safe to call twice): the lock file goes, the lock with it."""
        self._release()


def _unlock(fd: int, name: Path) -> None:
    try:
        name.unlink(missing_ok=True)
    finally:
        os.close(fd)


def _lock(path: Path) -> int:
    """An exclusive lock on `path`'s lock file, or OutputError naming the run that holds it. The
    file is unlinked on release, so a lock taken on a file just unlinked is retried."""
    name = lock_path(path)
    while True:
        try:
            fd = os.open(name, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as exc:
            raise write_error(path, exc) from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "unknown"
            os.close(fd)
            raise OutputError(f"another run (pid {holder}) is writing {path}: wait for it or choose"
                              " another output") from None
        if os.path.exists(name) and os.stat(name).st_ino == os.fstat(fd).st_ino:
            break
        os.close(fd)  # the holder released (and unlinked) it between our open and flock
    try:
        os.ftruncate(fd, 0)
        os.pwrite(fd, str(os.getpid()).encode(), 0)
    except OSError:
        pass  # the pid is only for the message of a refused run (a full disk may refuse it)
    return fd


def write_text_output(path: Path, text: str, *, overwrite: bool) -> None:
    """Write a small text output (JSON report, calibration) the same way: checked, written to
    the temporary file, renamed when complete; a failed write leaves nothing."""
    output = OutputFile(path, overwrite=overwrite)
    try:
        output.tmp.write_text(text, encoding="utf-8")
    except BaseException as exc:
        output.finish(type(exc), 0)
        if isinstance(exc, OSError):
            raise write_error(path, exc) from None
        raise
    output.finish(None, 1)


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

    def __init__(self, consume: Callable[[Any], None], *, name: str, maxsize: int = WRITE_BEHIND_FRAMES,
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
