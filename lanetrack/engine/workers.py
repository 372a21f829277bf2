"""Prepare (warp + threshold) in worker processes, so that it shares no GIL with tracking and
drawing: the process layer of `lanetrack.engine.runner`.

Prepare is stateless and about 60% of a frame's work. On threads, every return from one of its
OpenCV calls waited for the GIL while the tracker ran Python, and two threads gave 1.55-1.7x one
thread; a worker process has its own interpreter (docs/performance.md has the measurements).
Frames reach a worker through shared memory: a frame of a `SharedFrames` block by its index, any
other frame copied into a slot of the workers' own ring. Masks come back through shared slots.
A worker builds the video's detector (`lanetrack.engine.detectors`) and runs only its `prepare`.
"""

from __future__ import annotations

import multiprocessing
import pickle
import resource
import signal
import weakref
from collections import deque
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from multiprocessing import shared_memory
from multiprocessing.connection import Connection
from multiprocessing.process import BaseProcess
from typing import Self

import cv2
import numpy as np

from lanetrack.config import LanetrackConfig
from lanetrack.engine.detectors import Prepared, detector_for, warm_up_detector
from lanetrack.errors import LanetrackError
from lanetrack.geometry.birdseye import build_birdseye
from lanetrack.geometry.camera import camera_for
from lanetrack.io.video import VideoInfo

START_TIMEOUT_S = 60.0  # importing numpy and OpenCV takes 0.5 s here; a loaded machine, longer
STOP_TIMEOUT_S = 5.0
KIB = 1024
PRIVATE_MEMORY = "/proc/self/smaps_rollup"  # Linux 4.14+


class SharedBlock:
    """`count` uint8 arrays of one shape in one shared-memory block (owned: `close` frees it)."""

    def __init__(self, count: int, shape: tuple[int, ...]) -> None:
        self.count, self.shape = count, tuple(shape)
        size = count * int(np.prod(shape))
        self._memory = shared_memory.SharedMemory(create=True, size=max(1, size))
        # frombuffer holds the buffer: the mapping cannot be unmapped under an array taken from it
        self.array = np.frombuffer(self._memory.buf, np.uint8, size).reshape(count, *shape)  # type: ignore[arg-type]

    @property
    def name(self) -> str:
        return self._memory.name

    def close(self) -> None:
        """Free the block: now, or when the last array taken from it goes (a result keeps its
        frame); its name is removed at once either way."""
        self.array = np.empty((0, *self.shape), np.uint8)
        self._memory.unlink()
        try:
            self._memory.close()
        except BufferError:  # arrays from it are alive: they keep the mapping, SharedMemory must let go
            self._memory._buf = self._memory._mmap = None  # type: ignore[attr-defined]  # or its __del__ retries


class SharedFrames(Sequence[np.ndarray]):
    """Video frames in shared memory: a runner's prepare workers read them by index, without
    the copy each other frame costs (0.3-0.4 ms at 1280x720). Close it, or use it as a context
    manager, to free the memory."""

    def __init__(self, frames: Iterable[np.ndarray], shape: tuple[int, int, int], capacity: int) -> None:
        """The first `capacity` of `frames` (each of `shape`), copied in as they come: room for
        `capacity` frames is reserved, but only the pages filled take memory."""
        self._block = SharedBlock(capacity, shape)
        count = 0
        for target, frame in zip(self._block.array, frames, strict=False):
            target[...] = frame
            count += 1
        self._block.array.flags.writeable = False
        self._frames = self._block.array[:count]  # the filled part, sliced once
        self._address = self._frames.__array_interface__["data"][0]
        self._frame_bytes = int(np.prod(shape))

    def index_of(self, image: np.ndarray) -> int | None:
        """Which frame of this block `image` is (the array itself, not a copy), or None."""
        offset = image.__array_interface__["data"][0] - self._address
        index, rest = divmod(offset, self._frame_bytes)
        if rest or not 0 <= index < len(self._frames) or image.shape != self.shape:
            return None
        return index

    def __len__(self) -> int:
        return len(self._frames)

    def __getitem__(self, index):  # type: ignore[override]
        return self._frames[index]

    @property
    def name(self) -> str:
        return self._block.name

    @property
    def shape(self) -> tuple[int, ...]:
        return self._block.shape

    def close(self) -> None:
        self._frames = np.empty((0, *self.shape), np.uint8)
        self._block.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


@dataclass(frozen=True)
class WorkerUsage:
    """What one worker process has used so far (the bench adds it to the caller's own)."""

    cpu_s: float
    # resident MiB not shared with other processes (the shared frames it reads are counted in the
    # caller's own); None where unknown
    private_mb: float | None


@dataclass(frozen=True)
class Job:
    """A frame queued on a worker: its mask comes back in `slot`."""

    worker: int
    slot: int


def _serve(conn: Connection, config: LanetrackConfig, info: VideoInfo, ring: tuple[str, int, tuple],
           masks: tuple[str, int, tuple]) -> None:
    """A worker's loop: prepare the frames it is sent, in order, until told to stop (None)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C reaches the whole group: the caller stops us
    cv2.setNumThreads(1)
    attached: dict[str, shared_memory.SharedMemory] = {}
    try:
        detector = detector_for(config, build_birdseye(camera_for(config, info.size), config.perspective), info)
        warm_up_detector(config, detector, info)  # before "ready": the first frames it prepares pay no start-up
        ring_frames, mask_slots = (_attach(attached, *block) for block in (ring, masks))
        shared = None
        conn.send(("ready", None))
        while (message := conn.recv()) is not None:
            kind, *args = message
            if kind == "frames":
                shared = _attach(attached, *args)
            elif kind == "prepare":
                slot, shared_index = args
                try:
                    frame = ring_frames[slot] if shared_index is None else shared[shared_index]  # type: ignore[index]
                    mask_slots[slot], timings_ms = detector.prepare(frame)
                    conn.send(("done", timings_ms))
                except Exception as error:  # noqa: BLE001 - raised by the caller, in frame order
                    conn.send(("error", _portable(error)))
            elif kind == "usage":
                usage = resource.getrusage(resource.RUSAGE_SELF)
                private = proc_memory_mb(PRIVATE_MEMORY, "Private_Clean", "Private_Dirty")
                conn.send(("usage", WorkerUsage(usage.ru_utime + usage.ru_stime, private)))
    except EOFError:
        pass  # the caller is gone (killed): nothing to prepare for
    except Exception as error:  # noqa: BLE001 - a worker that cannot start says why
        conn.send(("failed", f"{type(error).__name__}: {error}"))
    finally:
        for memory in attached.values():
            memory.close()


def _attach(attached: dict[str, shared_memory.SharedMemory], name: str, count: int, shape: tuple) -> np.ndarray:
    """Arrays of a caller's SharedBlock, in this process (the caller owns and frees the block)."""
    if name not in attached:  # registered again with the caller's resource tracker: a no-op
        attached[name] = shared_memory.SharedMemory(name)
    return np.ndarray((count, *shape), np.uint8, attached[name].buf)


def _portable(error: Exception) -> Exception:
    """`error` if it survives pickling (to be raised in the caller), else a RuntimeError saying it."""
    try:
        pickle.dumps(error)
    except Exception:  # noqa: BLE001 - any pickling failure
        return RuntimeError(f"{type(error).__name__}: {error}")
    return error


def proc_memory_mb(path: str, *fields: str) -> float | None:
    """The sum, in MiB, of the named kB fields of a /proc memory file such as /proc/self/status
    (Linux; None elsewhere)."""
    total = 0
    try:
        with open(path, encoding="ascii") as lines:
            for line in lines:
                name, _, value = line.partition(":")
                if name in fields:
                    total += int(value.split()[0])
    except OSError:
        return None
    return total / KIB


class WorkerError(LanetrackError, RuntimeError):
    """A prepare worker process failed to start or exited."""


class PrepareWorkers:
    """`count` worker processes that prepare frames of one video for a runner, with at most
    `slots` frames between `submit` and `collect`.

    `submit` queues a frame on the least busy worker, or returns None when each has
    `queued_per_worker` frames not yet done (or no slot is free), so that the caller prepares it
    itself; `collect` returns a job's mask and stage times, or raises the error its frame gave.
    Close it to stop the processes and free the shared memory (a dropped one is closed when
    collected).
    """

    def __init__(self, config: LanetrackConfig, info: VideoInfo, mask_size: tuple[int, int],
                 count: int, slots: int, queued_per_worker: int) -> None:
        self._queued_per_worker = queued_per_worker
        self._ring = SharedBlock(slots, (info.height, info.width, 3))
        self._masks = SharedBlock(slots, (mask_size[1], mask_size[0]))
        self._free = deque(range(slots))
        self._pending: list[deque[int]] = [deque() for _ in range(count)]  # sent, not yet done
        self._replies: dict[int, tuple] = {}  # done, not yet collected
        self._shared_name: str | None = None
        context = multiprocessing.get_context("spawn")  # fork is unsafe beside the reader threads
        self._conns: list[Connection] = []
        self._processes: list[BaseProcess] = []
        self._closer = weakref.finalize(self, _shut_down, self._conns, self._processes, [self._ring, self._masks])
        blocks = [(block.name, block.count, block.shape) for block in (self._ring, self._masks)]
        try:
            for _ in range(count):
                conn, child = context.Pipe()
                process = context.Process(target=_serve, args=(child, config, info, *blocks), daemon=True,
                                          name="lanetrack-prepare")
                process.start()
                child.close()
                self._conns.append(conn)
                self._processes.append(process)
            for worker in range(count):
                if not self._conns[worker].poll(START_TIMEOUT_S):
                    raise WorkerError(f"prepare worker {self._processes[worker].pid} did not start within"
                                      f" {START_TIMEOUT_S:.0f} s")
                self._reply(worker, "ready")
        except BaseException:
            self.close()  # the workers already started, and the shared memory
            raise

    def submit(self, frame: np.ndarray, shared: SharedFrames | None, index: int | None) -> Job | None:
        """Queue `frame` (item `index` of `shared`, or copied into the ring when `shared` is None)."""
        for worker in range(len(self._pending)):
            self._take_arrived(worker)
        worker = min(range(len(self._pending)), key=lambda w: len(self._pending[w]))
        if len(self._pending[worker]) >= self._queued_per_worker or not self._free:
            return None
        if shared is not None and shared.name != self._shared_name:
            for each in range(len(self._conns)):
                self._send(each, ("frames", shared.name, len(shared), shared.shape))
            self._shared_name = shared.name
        slot = self._free.popleft()
        if shared is None:
            self._ring.array[slot] = frame
        self._send(worker, ("prepare", slot, None if shared is None else index))
        self._pending[worker].append(slot)
        return Job(worker, slot)

    def done(self, job: Job) -> bool:
        """Whether the worker has finished `job` (without waiting)."""
        self._take_arrived(job.worker)
        return job.slot in self._replies

    def collect(self, job: Job) -> Prepared:
        """The mask of `job` (a copy: the slot is reused) and its stage times."""
        while job.slot not in self._replies:
            self._take_reply(job.worker)
        kind, value = self._replies.pop(job.slot)
        mask = self._masks.array[job.slot].copy()
        self._free.append(job.slot)
        if kind == "error":
            raise value
        return mask, value

    def drain(self) -> None:
        """Wait out the jobs nobody collected (a run stopped early), so the next run starts clean."""
        for worker, pending in enumerate(self._pending):
            while pending:
                self._take_reply(worker)
        self._free.extend(self._replies)
        self._replies.clear()

    def _take_arrived(self, worker: int) -> None:
        """Read the replies the worker has already sent, without waiting."""
        while self._pending[worker] and self._conns[worker].poll():
            self._take_reply(worker)

    def _take_reply(self, worker: int) -> None:
        """Read the worker's next reply: its oldest pending frame is done."""
        self._replies[self._pending[worker][0]] = self._reply(worker, "done", "error")
        self._pending[worker].popleft()

    def usage(self) -> list[WorkerUsage]:
        """CPU and memory each worker has used (call between runs, with no job queued)."""
        for worker in range(len(self._conns)):
            self._send(worker, ("usage",))
        return [self._reply(worker, "usage")[1] for worker in range(len(self._conns))]

    def close(self) -> None:
        self._closer()

    def _send(self, worker: int, message: tuple) -> None:
        try:
            self._conns[worker].send(message)
        except OSError:
            raise self._exited(worker) from None

    def _reply(self, worker: int, *expected: str) -> tuple:
        try:
            reply = self._conns[worker].recv()
        except (EOFError, OSError):
            raise self._exited(worker) from None
        if reply[0] == "failed":
            raise WorkerError(f"prepare worker could not start: {reply[1]}")
        if reply[0] not in expected:
            raise WorkerError(f"prepare worker sent {reply[0]!r}, expected {' or '.join(expected)}")
        return reply

    def _exited(self, worker: int) -> WorkerError:
        process = self._processes[worker]
        process.join(STOP_TIMEOUT_S)
        return WorkerError(f"prepare worker {process.pid} exited (code {process.exitcode})")


def _shut_down(conns: list[Connection], processes: list, blocks: list[SharedBlock]) -> None:
    """Stop the workers (they finish the frame in hand) and free the shared memory."""
    for conn in conns:
        try:
            conn.send(None)
        except OSError:
            pass  # already gone
    for process in processes:
        process.join(STOP_TIMEOUT_S)
        if process.is_alive():
            process.terminate()
            process.join(STOP_TIMEOUT_S)
    for conn in conns:
        conn.close()
    for block in blocks:
        block.close()
