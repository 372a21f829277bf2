"""The prepare step of a frame (bird's-eye warp, then the lane mask) and the worker processes that
run it ahead of the tracker.

Preparing depends on nothing but the frame, so frames can be prepared in parallel. Threads do
not do it well: the tracker is Python and holds the GIL, and every OpenCV call of the mask then
waits for the GIL on its way back. Worker processes have a GIL each. Frames reach them through a
ring of shared-memory slots (a copy of each frame, no pickling) and their masks come back the
same way; the pipes carry only slot numbers and timings.

The workers are forked from a clean server process (multiprocessing's "forkserver"; "spawn"
where there is none) that has imported this module once, so starting them takes milliseconds
after the first time and never forks a process that has threads running (OpenCV's or Rerun's).
"""

from __future__ import annotations

import multiprocessing
import resource
import signal
import time
import weakref
from collections import deque
from collections.abc import Iterable, Iterator
from multiprocessing import shared_memory
from multiprocessing.connection import Connection, wait

import cv2
import numpy as np

from lanetrack.birdseye import Birdseye
from lanetrack.config import ThresholdConfig
from lanetrack.threshold import lane_mask

PREPARE_STAGES = ("warp", "threshold")
READY = "ready"
WORKER_START_TIMEOUT_S = 60.0  # the first start imports OpenCV and numpy in the server process
WORKER_STOP_TIMEOUT_S = 5.0


class PrepareError(RuntimeError):
    """A prepare worker process failed or exited."""


def prepare_frame(birdseye: Birdseye, cfg: ThresholdConfig, frame: np.ndarray) -> tuple[np.ndarray, dict[str, float]]:
    """The lane mask of one input frame (work resolution) and the milliseconds of each step."""
    started = time.perf_counter()
    warped = birdseye.warp(frame)
    warped_at = time.perf_counter()
    mask = lane_mask(warped, cfg, scale=birdseye.work_scale)
    done = time.perf_counter()
    return mask, {"warp": (warped_at - started) * 1e3, "threshold": (done - warped_at) * 1e3}


def _context() -> multiprocessing.context.BaseContext:
    if "forkserver" not in multiprocessing.get_all_start_methods():
        return multiprocessing.get_context("spawn")
    context = multiprocessing.get_context("forkserver")
    # The workers import the parent's main module, and with it usually the whole library: have the
    # server import it once (forkserver's own "__main__" preload does not happen in Python 3.11).
    context.set_forkserver_preload([__name__, "lanetrack.engine"])
    return context


def _serve(conn: Connection, frames_name: str, masks_name: str, frames_shape: tuple[int, ...],
           masks_shape: tuple[int, ...], birdseye: Birdseye, cfg: ThresholdConfig) -> None:
    """A worker's loop: prepare the frame in each slot it is sent until it gets None (answered
    with the worker's resource usage) or the pipe closes. Ctrl+C is the parent's to handle."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    cv2.setNumThreads(1)  # one worker per core: OpenCV's own threads would only compete
    frames_memory = shared_memory.SharedMemory(frames_name)
    masks_memory = shared_memory.SharedMemory(masks_name)
    frames = np.ndarray(frames_shape, np.uint8, frames_memory.buf)
    masks = np.ndarray(masks_shape, np.uint8, masks_memory.buf)
    try:
        conn.send(READY)
        while (slot := conn.recv()) is not None:
            try:
                masks[slot], timings = prepare_frame(birdseye, cfg, frames[slot])
            except Exception as error:  # noqa: BLE001 - any failure is the parent's to raise
                conn.send(PrepareError(f"preparing a frame failed: {type(error).__name__}: {error}"))
            else:
                conn.send(timings)
        conn.send(resource.getrusage(resource.RUSAGE_SELF))
    except (EOFError, BrokenPipeError):
        pass  # the parent is gone
    finally:
        del frames, masks  # views of the shared memory must go before it can close
        frames_memory.close()
        masks_memory.close()


def _release(processes: list, conns: list[Connection], memories: list[shared_memory.SharedMemory],
             usage: list[resource.struct_rusage]) -> None:
    """Stop the workers, collect their resource usage and free the shared memory (also run if
    the owner is garbage-collected)."""
    for conn in conns:
        try:
            conn.send(None)
        except OSError:
            pass
    for conn in conns:
        try:  # replies to frames still in flight come first
            while conn.poll(WORKER_STOP_TIMEOUT_S):
                if isinstance(reply := conn.recv(), resource.struct_rusage):
                    usage.append(reply)
                    break
        except (EOFError, OSError):
            pass
        conn.close()
    for process in processes:
        process.join(WORKER_STOP_TIMEOUT_S)
        if process.is_alive():
            process.terminate()
            process.join()
    for memory in memories:
        memory.close()
        memory.unlink()


class PrepareWorkers:
    """`count` worker processes that prepare frames of `frame_shape` in the order they are given,
    with up to `slots` frames in flight. Call `close()` when done (it also runs if the object is
    garbage-collected); `usage` then holds each worker's `resource.getrusage` (CPU time, peak
    memory), which the parent's own usage does not include."""

    def __init__(self, birdseye: Birdseye, cfg: ThresholdConfig, frame_shape: tuple[int, int, int], *,
                 count: int, slots: int) -> None:
        if count < 1 or slots < count:
            raise ValueError(f"need at least one worker and a slot per worker, got {count} and {slots}")
        self.count, self.slots = count, slots
        work_height, work_width = birdseye.map1.shape[:2]
        frames_shape, masks_shape = (slots, *frame_shape), (slots, work_height, work_width)
        memories = [shared_memory.SharedMemory(create=True, size=int(np.prod(shape)))
                    for shape in (frames_shape, masks_shape)]
        processes: list = []
        self._conns: list[Connection] = []
        self.usage: list[resource.struct_rusage] = []
        self._finalizer = weakref.finalize(self, _release, processes, self._conns, memories, self.usage)
        self._frames = np.ndarray(frames_shape, np.uint8, memories[0].buf)
        self._masks = np.ndarray(masks_shape, np.uint8, memories[1].buf)
        context = _context()
        try:
            for _ in range(count):
                parent, child = context.Pipe()
                process = context.Process(
                    target=_serve, daemon=True, name="lanetrack-prepare",
                    args=(child, memories[0].name, memories[1].name, frames_shape, masks_shape, birdseye, cfg),
                )
                process.start()
                child.close()
                processes.append(process)
                self._conns.append(parent)
            for conn, process in zip(self._conns, processes):
                wait([conn, process.sentinel], WORKER_START_TIMEOUT_S)
                if not conn.poll() or conn.recv() != READY:
                    raise EOFError
        except (OSError, EOFError):
            self.close()
            raise PrepareError(
                "the prepare worker processes did not start (a script that runs LaneEngine.run with"
                " threads > 1 must start its work under `if __name__ == \"__main__\":`)"
            ) from None
        except BaseException:
            self.close()
            raise

    def map(self, frames: Iterable[np.ndarray]) -> Iterator[tuple[np.ndarray, dict[str, float]]]:
        """The mask and step timings of each frame, in order; the masks are the caller's."""
        in_flight: deque[int] = deque()
        for number, frame in enumerate(frames):
            slot = number % self.slots
            np.copyto(self._frames[slot], frame)
            self._conns[number % self.count].send(slot)
            in_flight.append(number)
            if len(in_flight) == self.slots:
                yield self._receive(in_flight.popleft())
        while in_flight:
            yield self._receive(in_flight.popleft())

    def _receive(self, number: int) -> tuple[np.ndarray, dict[str, float]]:
        try:
            reply = self._conns[number % self.count].recv()
        except (EOFError, OSError):
            raise PrepareError("a prepare worker process exited unexpectedly") from None
        if isinstance(reply, PrepareError):
            raise reply
        return self._masks[number % self.slots].copy(), reply

    def close(self) -> None:
        """Stop the workers and free the shared memory (safe to call twice)."""
        self._frames = self._masks = None
        self._finalizer()
