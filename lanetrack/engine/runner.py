"""The parallel runner: a `Pipeline` run over `threads` cores, with the process-wide settings that
pay off while it runs, and the same results in the same order as the pipeline alone.

`threads - 1` worker processes (`lanetrack.engine.workers`; processes, not threads, so that prepare does
not wait for the GIL) prepare up to LOOK_AHEAD frames ahead, while the calling thread detects
(search + track: in frame order) each frame once its mask is back. When every worker already has
QUEUED_PER_WORKER frames waiting, a frame stays here, and the calling thread prepares it ahead of
its turn while it waits for a worker: no core idles. A frame that lies in the runner's
`SharedFrames` block reaches a worker by its index; any other is copied into the workers' ring.

For as long as the runner is open (`with`) it sets, and restores after:
- Python's thread switch interval to GIL_SWITCH_INTERVAL_S: a thread back from a pipe or an
  OpenCV call waits for the GIL until the running one yields it, and the 5 ms default stalls the
  video reader and writer threads behind 1-5 ms stages;
- OpenCV's threads to one per call, with workers (its own splitting of small images costs more
  than it saves once the stages use the cores).
"""

from __future__ import annotations

import os
import resource
import sys
from collections import deque
from collections.abc import Iterable, Iterator
from concurrent.futures import Future
from dataclasses import dataclass
from typing import Self

import cv2

from lanetrack.engine.detectors import Prepared
from lanetrack.engine.pipeline import Pipeline
from lanetrack.engine.workers import Job, PrepareWorkers, SharedFrames, WorkerUsage
from lanetrack.frame import Frame, FrameResult

LOOK_AHEAD = 3  # frames prepared ahead of the one being detected (bounds memory and latency)
QUEUED_PER_WORKER = 3  # frames waiting on each worker; the calling thread prepares any beyond
GIL_SWITCH_INTERVAL_S = 0.0002


def tree_cpu_s() -> float:
    """User + system CPU seconds of this process (all threads) and of its children that have
    ended and been waited for (ffmpeg decoders and encoders, worker processes): a run's whole
    CPU is the difference of two readings, once its children are gone."""
    own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def usable_cores() -> int:
    """CPU cores this process may run on (its affinity, not the machine's total)."""
    affinity = getattr(os, "sched_getaffinity", None)
    return len(affinity(0)) if affinity else os.cpu_count() or 1


@dataclass
class _Queued:
    """A frame waiting for its turn: on a worker (`job`), or here, perhaps prepared early
    (`ready`: its mask and stage times) while this thread waited for a worker."""

    frame: Frame
    job: Job | None
    ready: Future[Prepared] | None = None


class ParallelRunner:
    """Runs `pipeline` on `threads` cores (default: the usable cores) inside a `with` block, which
    starts the workers once for every `results` call until it ends. `shared`: a block the frames
    may come from, read by the workers without a copy."""

    def __init__(self, pipeline: Pipeline, threads: int | None = None, *, shared: SharedFrames | None = None) -> None:
        self.pipeline, self.shared = pipeline, shared
        self.threads = max(1, threads if threads is not None else usable_cores())
        self._workers: PrepareWorkers | None = None
        self._restore: tuple[float, int] | None = None

    def __enter__(self) -> Self:
        self._restore = sys.getswitchinterval(), cv2.getNumThreads()
        sys.setswitchinterval(GIL_SWITCH_INTERVAL_S)
        try:
            if self.threads > 1:
                cv2.setNumThreads(1)
                self._workers = PrepareWorkers(self.pipeline.config, self.pipeline.info, self.pipeline.mask_size,
                                               self.threads - 1, slots=LOOK_AHEAD + 1,
                                               queued_per_worker=QUEUED_PER_WORKER)
        except BaseException:
            self.__exit__()
            raise
        return self

    def __exit__(self, *exc_info: object) -> None:
        if self._workers is not None:
            self._workers.close()
            self._workers = None
        if self._restore is not None:
            switch_interval, opencv_threads = self._restore
            sys.setswitchinterval(switch_interval)
            cv2.setNumThreads(opencv_threads)
            self._restore = None

    def reset(self) -> None:
        self.pipeline.reset()

    def worker_usage(self) -> list[WorkerUsage]:
        """CPU and memory of the running prepare workers (none outside the `with` block)."""
        return self._workers.usage() if self._workers is not None else []

    def results(self, frames: Iterable[Frame]) -> Iterator[FrameResult]:
        """The pipeline's results of `frames`, in order (inside the `with` block)."""
        if self._restore is None:
            raise RuntimeError("a ParallelRunner runs inside its `with` block")
        if self._workers is None:
            yield from self.pipeline.results(frames)
            return
        workers, queued = self._workers, deque[_Queued]()
        try:
            for frame in frames:
                queued.append(_Queued(frame, self._submit(workers, frame)))
                if len(queued) > LOOK_AHEAD:
                    yield self._finish(queued, workers)
            while queued:
                yield self._finish(queued, workers)
        finally:
            workers.drain()  # the frames nobody collected (a run stopped early)

    def _submit(self, workers: PrepareWorkers, frame: Frame) -> Job | None:
        if frame.image.shape != self.pipeline.frame_shape:
            return None  # it stays here: `Pipeline.prepare` raises for it in its turn
        index = self.shared.index_of(frame.image) if self.shared is not None else None
        return workers.submit(frame.image, None if index is None else self.shared, index)

    def _finish(self, queued: deque[_Queued], workers: PrepareWorkers) -> FrameResult:
        """Detect the oldest queued frame. While its worker is not done with it, this thread
        prepares the later frames that are left to it, instead of waiting."""
        head = queued.popleft()
        if head.job is None:
            prepared = self.pipeline.prepare(head.frame) if head.ready is None else head.ready.result()
        else:
            while not workers.done(head.job):
                later = next((entry for entry in queued if entry.job is None and entry.ready is None), None)
                if later is None:
                    break
                later.ready = self._prepared_early(later.frame)
            prepared = workers.collect(head.job)
        return self.pipeline.detect(head.frame, *prepared)

    def _prepared_early(self, frame: Frame) -> Future[Prepared]:
        """`Pipeline.prepare` before the frame's turn, as a done future: its error waits for that turn."""
        future: Future[Prepared] = Future()
        try:
            future.set_result(self.pipeline.prepare(frame))
        except Exception as error:  # noqa: BLE001 - re-raised in frame order by `result()`
            future.set_exception(error)
        return future
