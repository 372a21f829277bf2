"""The local batch runner: a pool of worker processes, one video at a time each, on one core each.

A hand-made pool rather than `concurrent.futures`: a worker that dies (out of memory, a crash in
a decoder) must cost only the video it was on, and an executor breaks as a whole; and progress
and the stop request travel on each worker's own pipe. Workers run in their own process group,
so a Ctrl+C at the terminal reaches only the driver, which then asks each worker to stop at its
next progress report: the video it is on keeps `.partial` outputs, and nothing else is lost.
(In the terminal's group, the ffmpeg decoders would also get the SIGINT and end their videos
early, and those could count as done.)
"""

from __future__ import annotations

import multiprocessing
import os
import signal
from collections import deque
from collections.abc import Generator, Sequence
from multiprocessing.connection import Connection, wait
from typing import Any

from lanetrack.batch.task import (
    STOP_TIMEOUT_S,
    BatchJob,
    FramesDone,
    RunnerEvent,
    VideoDone,
    failed_summary,
    one_core,
    one_line,
    run_task,
)


def _worker(conn: Connection) -> None:
    os.setpgid(0, 0)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    one_core()

    def progress(frames: int) -> None:
        try:
            conn.send(("frames", frames))
            stop = conn.poll()  # the only thing the driver sends while a video runs
        except OSError:  # the driver is gone
            stop = True
        if stop:
            raise KeyboardInterrupt

    while True:
        try:
            message = conn.recv()
        except (EOFError, OSError):
            return
        if message[0] != "job":
            return
        _, index, job = message
        try:
            summary = run_task(job, progress)
        except KeyboardInterrupt:
            return
        except Exception as error:  # noqa: BLE001 - its summary could not be written (a full disk, say)
            summary = failed_summary(job, one_line(error))
        try:
            conn.send(("done", index, summary))
        except OSError:
            return


class _Worker:
    def __init__(self, context: Any) -> None:
        self.conn, child = context.Pipe()
        self.process = context.Process(target=_worker, args=(child,), name="lanetrack-batch", daemon=True)
        self.process.start()
        child.close()
        self.index: int | None = None  # the job it is on

    def give(self, index: int, job: BatchJob) -> None:
        self.index = index
        self.conn.send(("job", index, job))

    def stop(self) -> None:
        try:
            self.conn.send(("stop",))
        except OSError:
            pass


def run_pool(jobs: Sequence[BatchJob], workers: int) -> Generator[RunnerEvent, None, None]:
    """Run `jobs` on `workers` processes; events in the order they happen. Closing the generator
    (or an interrupt in the caller while it waits here) stops the workers: running videos end
    with `.partial` outputs, finished ones are kept."""
    context = multiprocessing.get_context("spawn")  # fork is unsafe beside the reader threads
    todo = deque(range(len(jobs)))
    pool = [_Worker(context) for _ in range(min(workers, len(jobs)))]

    def next_job(worker: _Worker) -> None:
        if todo:
            index = todo.popleft()
            worker.give(index, jobs[index])
        else:
            worker.index = None
            worker.stop()

    try:
        for worker in pool:
            next_job(worker)
        while busy := {worker.conn: worker for worker in pool if worker.index is not None}:
            for ready in wait(list(busy)):
                worker = busy[ready]  # type: ignore[index]  # wait() returns the connections it was given
                index = worker.index
                assert index is not None
                try:
                    message = worker.conn.recv()
                except (EOFError, OSError):  # it died: only its own video is lost
                    worker.process.join()
                    yield VideoDone(index, failed_summary(
                        jobs[index], f"worker process died (exit code {worker.process.exitcode})"))
                    pool[pool.index(worker)] = worker = _Worker(context)
                    next_job(worker)
                    continue
                if message[0] == "frames":
                    yield FramesDone(message[1])
                else:
                    yield VideoDone(message[1], message[2])
                    next_job(worker)
    finally:
        _stop(pool)


def _stop(pool: list[_Worker]) -> None:
    """Ask every worker to stop and wait (bounded) until each has exited."""
    for worker in pool:
        worker.stop()
    for worker in pool:
        worker.process.join(STOP_TIMEOUT_S)
        if worker.process.is_alive():
            worker.process.kill()
            worker.process.join()
        worker.conn.close()
