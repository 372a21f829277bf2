"""The Ray batch runner: the same per-video task (`batch.run_task`) as a Ray task, one CPU each.

Tasks write their outputs themselves, so on a cluster the inputs and OUTDIR must be on a
filesystem every node sees at the same path; only the summaries come back to the driver.
Progress goes through a small counter actor the tasks add their frames to (fire and forget);
stopping cancels the running tasks, which Ray does by raising KeyboardInterrupt in them, so
their videos keep `.partial` outputs like on the local pool.
"""

from __future__ import annotations

import logging
import re
import signal
import socket
import threading
from collections.abc import Generator, Sequence
from typing import Any

from lanetrack.batch.task import (
    PROGRESS_INTERVAL_S,
    STOP_TIMEOUT_S,
    BatchJob,
    FramesDone,
    RunnerEvent,
    VideoDone,
    failed_summary,
    one_core,
    run_task,
)
from lanetrack.errors import LanetrackError
from lanetrack.io.signals import STOP_SIGNALS

LOCAL = "local"  # the address that starts a Ray instance on this machine
CLIENT_PORT = 10001  # Ray Client's port, when a ray:// address names none
# a cluster's head accepts a TCP connection at once: an address that does not within this long is
# reported, where Ray's own connect would retry for minutes
CONNECT_TIMEOUT_S = 10.0


class RaySetupError(LanetrackError, RuntimeError):
    """Ray cannot be used as asked: not installed, not an address, nothing answering there."""


class FrameCounter:
    """Frames done by all tasks since the driver last took them (a Ray actor)."""

    def __init__(self) -> None:
        self.frames = 0

    def add(self, frames: int) -> None:
        self.frames += frames

    def take(self) -> int:
        frames, self.frames = self.frames, 0
        return frames


def video_task(job: BatchJob, counter: Any) -> dict[str, Any]:
    """`run_task` on a Ray worker, reporting its frames to the `counter` actor."""
    one_core()
    return run_task(job, lambda frames: counter.add.remote(frames))


def import_ray() -> Any:
    try:
        import ray
    except ImportError:
        raise RaySetupError("--ray needs Ray: pip install 'lanetrack[ray]'") from None
    return ray


def check_address(address: str) -> None:
    """Refuse what cannot be a Ray address (most likely an input taken for one: `--ray` takes
    the word after it when that is not an option)."""
    if address in (LOCAL, "auto") or address.startswith("ray://") or re.fullmatch(r"[\w.-]+:\d+", address):
        return
    raise RaySetupError(f"--ray {address}: not a Ray address (give auto, ray://HOST:10001 or HOST:PORT;"
                        " with no address, put --ray after the inputs)")


def check_listening(address: str) -> None:
    """Refuse an address (HOST:PORT or ray://HOST[:PORT]) where nothing accepts a connection,
    within CONNECT_TIMEOUT_S; 'auto' is left to Ray, which finds no cluster at once."""
    match = re.fullmatch(r"(?:ray://)?\[?([^\]/]+?)\]?(?::(\d+))?/?", address)
    if address == "auto" or match is None or (match[2] is None and not address.startswith("ray://")):
        return
    host, port = match[1], int(match[2] or CLIENT_PORT)
    try:
        socket.create_connection((host, port), timeout=CONNECT_TIMEOUT_S).close()
    except TimeoutError:
        raise RaySetupError(f"cannot reach Ray at {address}: no answer from {host}:{port}"
                            f" within {CONNECT_TIMEOUT_S:.0f} s") from None
    except OSError as error:
        raise RaySetupError(f"cannot reach Ray at {address}: nothing listens at {host}:{port}"
                            f" ({(error.strerror or str(error)).lower()})") from None


def run_ray(jobs: Sequence[BatchJob], address: str, workers: int | None) -> Generator[RunnerEvent, None, None]:
    """Run `jobs` as Ray tasks on a local instance (`address` LOCAL, `workers` CPUs) or on the
    cluster at `address` ('auto', 'ray://HOST:10001'); at most `workers` at a time when given.
    A Ray already initialized in this process is used as it is (and left running)."""
    ray = import_ray()
    started_here = not ray.is_initialized()
    if started_here:
        if address != LOCAL:
            check_listening(address)
        quiet: dict[str, Any] = {"logging_level": logging.ERROR, "log_to_driver": False}
        try:
            if address == LOCAL:
                init_keeping_stop_handlers(ray, num_cpus=workers, include_dashboard=False, **quiet)
            else:
                init_keeping_stop_handlers(ray, address=address, **quiet)
        except Exception as error:  # noqa: BLE001 - Ray's errors for a missing cluster vary by version
            raise RaySetupError(f"cannot {'start' if address == LOCAL else 'reach'} Ray at {address}:"
                                f" {_first_line(error)}") from None
    try:
        yield from _run(ray, jobs, workers)
    finally:
        if started_here:
            ray.shutdown()


def init_keeping_stop_handlers(ray: Any, **options: Any) -> None:
    """`ray.init(**options)`, with this process's stop-signal handlers put back after it. Ray
    takes SIGTERM over in the driver (a SystemExit, and a crash report from its C++ side), so a
    `kill` would end the batch without its summary and with the running videos' outputs in an
    unknown state, instead of stopping it as Ctrl+C does (`lanetrack.io.signals`)."""
    handlers = {signum: signal.getsignal(signum) for signum in STOP_SIGNALS}
    try:
        ray.init(**options)
    finally:
        if threading.current_thread() is threading.main_thread():
            for signum, handler in handlers.items():
                if handler is not None:  # None: set outside Python, nothing to put back
                    signal.signal(signum, handler)


def _run(ray: Any, jobs: Sequence[BatchJob], workers: int | None) -> Generator[RunnerEvent, None, None]:
    counter = ray.remote(num_cpus=0)(FrameCounter).remote()
    task = ray.remote(num_cpus=1)(video_task)
    todo = list(range(len(jobs)))[::-1]
    running: dict[Any, int] = {}

    def submit() -> None:
        while todo and (workers is None or len(running) < workers):
            index = todo.pop()
            running[task.remote(jobs[index], counter)] = index

    submit()
    try:
        while running:
            ready, _ = ray.wait(list(running), num_returns=len(running), timeout=PROGRESS_INTERVAL_S)
            if frames := ray.get(counter.take.remote()):
                yield FramesDone(frames)
            for ref in ready:
                index = running.pop(ref)
                try:
                    summary = ray.get(ref)
                except ray.exceptions.RayError as error:  # the worker or its node died
                    summary = failed_summary(jobs[index], f"Ray task failed: {_first_line(error)}")
                yield VideoDone(index, summary)
            submit()
    finally:
        for ref in running:
            ray.cancel(ref)
        if running:
            ray.wait(list(running), num_returns=len(running), timeout=STOP_TIMEOUT_S)


def _first_line(error: BaseException) -> str:
    lines = [line.strip() for line in str(error).splitlines() if line.strip()]
    return lines[-1] if lines else type(error).__name__
