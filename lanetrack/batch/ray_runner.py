"""The Ray batch runner: the same per-video task (`batch.run_task`) as a Ray task, one CPU each.

Tasks write their outputs themselves, so on a cluster the inputs and OUTDIR must be on a
filesystem every node sees at the same path; only the summaries come back to the driver.
Progress goes through a small counter actor the tasks add their frames to (fire and forget).

Ray's driver runs in a child process of the batch (`_drive`), in its own process group, its
output streams in a log file, and sends the batch its events on a pipe. So nothing of Ray (its
messages, its signal handlers, its core worker aborting as a signal lands) reaches the console
or the batch's exit, and a driver that dies or a Ray node that is lost ends in `RayLost`, after
which the batch still writes its summary. Faults Ray can recover from it does: a task whose
worker died is retried (VIDEO_RETRIES), the counter actor is restarted, and a progress count
that fails is only a progress bar that lags. Stopping (closing the generator) asks the driver
to cancel the running tasks, which Ray does by raising KeyboardInterrupt in them, so their
videos keep `.partial` outputs like on the local pool.
"""

from __future__ import annotations

import contextlib
import logging
import multiprocessing
import os
import re
import signal
import socket
import sys
import tempfile
from collections.abc import Generator, Sequence
from multiprocessing.connection import Connection
from pathlib import Path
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

LOCAL = "local"  # the address that starts a Ray instance on this machine
CLIENT_PORT = 10001  # Ray Client's port, when a ray:// address names none
# a cluster's head accepts a TCP connection at once: an address that does not within this long is
# reported, where Ray's own connect would retry for minutes
CONNECT_TIMEOUT_S = 10.0
VIDEO_RETRIES = 2  # runs of a video again after its worker process died (killed, out of memory)


class RaySetupError(LanetrackError, RuntimeError):
    """Ray cannot be used as asked: not installed, not an address, nothing answering there."""


class RayLost(LanetrackError, RuntimeError):
    """The batch lost Ray part-way (its node or its driver process died): the message says why,
    on one line; the videos it did not finish are to be done again."""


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

    def progress(frames: int) -> None:
        try:
            counter.add.remote(frames)
        except Exception:  # noqa: BLE001 - a count the actor misses costs the progress bar, not the video
            pass

    return run_task(job, progress)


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
    A Ray already initialized in this process is used as it is (and left running). Raises
    RaySetupError before any video runs, RayLost after some may have."""
    ray = sys.modules.get("ray")
    if ray is not None and ray.is_initialized():
        address = ray.get_runtime_context().gcs_address  # the driver joins it, and leaves it running
    elif address != LOCAL:
        check_listening(address)
    log_fd, log_name = tempfile.mkstemp(prefix="lanetrack-ray-", suffix=".log")
    os.close(log_fd)
    context = multiprocessing.get_context("spawn")
    conn, child = context.Pipe()
    driver = context.Process(target=_drive, args=(child, jobs, address, workers, log_name), name="lanetrack-ray",
                             daemon=True)
    driver.start()
    child.close()
    lost = None
    try:
        while True:
            try:
                message = conn.recv()
            except (EOFError, OSError):
                driver.join(STOP_TIMEOUT_S)
                message = ("lost", f"the Ray driver process ended (exit code {driver.exitcode})")
            if message[0] == "frames":
                yield FramesDone(message[1])
            elif message[0] == "done":
                yield VideoDone(message[1], message[2])
            elif message[0] == "setup":
                raise RaySetupError(message[1])
            elif message[0] == "lost":
                lost = RayLost(f"{message[1]}; Ray's log: {log_name}")
                raise lost
            else:  # "end": every video returned
                break
    finally:
        with contextlib.suppress(OSError):
            conn.send(("stop",))
        # the driver cancels its tasks (each finishing its partial outputs) and shuts Ray down
        driver.join(STOP_TIMEOUT_S + CONNECT_TIMEOUT_S)
        if driver.is_alive() or driver.exitcode != 0:  # hung, or died without shutting Ray down
            with contextlib.suppress(ProcessLookupError):  # its group: what is left of the Ray processes it started
                os.killpg(driver.pid, signal.SIGKILL)  # type: ignore[arg-type]  # started: it has a pid
            driver.join()
        conn.close()
        if lost is None:  # kept to say what happened when Ray was lost
            Path(log_name).unlink(missing_ok=True)


def _drive(conn: Connection, jobs: Sequence[BatchJob], address: str, workers: int | None, log_name: str) -> None:
    """The Ray driver (a child process): start or join Ray, run the jobs, send the events."""
    os.setpgid(0, 0)  # a Ctrl+C at the terminal reaches the batch, which then stops this process
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    log_fd = os.open(log_name, os.O_WRONLY | os.O_APPEND)
    os.dup2(log_fd, 1)
    os.dup2(log_fd, 2)
    ray = import_ray()
    try:
        if address == LOCAL:
            ray.init(num_cpus=workers, include_dashboard=False, logging_level=logging.ERROR, log_to_driver=False)
        else:
            ray.init(address=address, logging_level=logging.ERROR, log_to_driver=False)
    except Exception as error:  # noqa: BLE001 - Ray's errors for a missing cluster vary by version
        conn.send(("setup", f"cannot {'start' if address == LOCAL else 'reach'} Ray at {address}:"
                            f" {_first_line(error)}"))
        return
    try:
        _run(ray, conn, jobs, workers)
    finally:
        ray.shutdown()


def _run(ray: Any, conn: Connection, jobs: Sequence[BatchJob], workers: int | None) -> None:
    counter = ray.remote(num_cpus=0, max_restarts=-1)(FrameCounter).remote()
    task = ray.remote(num_cpus=1, max_retries=VIDEO_RETRIES)(video_task)
    todo = list(range(len(jobs)))[::-1]
    running: dict[Any, int] = {}
    taking = counter.take.remote()  # one count in flight: a restarting actor answers it late, or never

    def submit() -> None:
        while todo and (workers is None or len(running) < workers):
            index = todo.pop()
            running[task.remote(jobs[index], counter)] = index

    submit()
    try:
        while running:
            ready, _ = ray.wait(list(running), num_returns=len(running), timeout=PROGRESS_INTERVAL_S)
            if conn.poll():  # the batch stops (or is gone)
                return
            if ray.wait([taking], timeout=0)[0]:
                try:
                    if frames := ray.get(taking):
                        conn.send(("frames", frames))
                except ray.exceptions.RayError:  # the actor died: its restart counts from zero
                    pass
                taking = counter.take.remote()
            for ref in ready:
                index = running.pop(ref)
                try:
                    summary = ray.get(ref)
                except ray.exceptions.LocalRayletDiedError as error:
                    running.clear()  # their tasks went with the node: nothing to cancel
                    conn.send(("lost", f"the Ray node was lost ({_first_line(error)})"))
                    return
                except ray.exceptions.RayError as error:  # its worker died more often than it is retried
                    summary = failed_summary(jobs[index], f"Ray task failed: {_first_line(error)}")
                conn.send(("done", index, summary))
            submit()
        conn.send(("end",))
    except OSError:  # the batch is gone
        pass
    finally:
        for ref in running:
            ray.cancel(ref)
        if running:
            ray.wait(list(running), num_returns=len(running), timeout=STOP_TIMEOUT_S)


def _first_line(error: BaseException) -> str:
    lines = [line.strip() for line in str(error).splitlines() if line.strip()]
    return lines[-1] if lines else type(error).__name__
