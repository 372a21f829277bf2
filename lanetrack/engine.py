"""The frame loop: owns one video's state (camera maps, tracker) and turns each input frame into
a typed `FrameResult` that sinks (MP4 writer, telemetry, Rerun, benchmark) consume.

Stages are timed individually and hold no state themselves; `LaneEngine.run` overlaps them,
preparing frames in worker processes while this thread tracks and draws, in frame order (see the
class).
"""

from __future__ import annotations

import os
import sys
import time
from collections import deque
from collections.abc import Iterable, Iterator
from concurrent.futures import Future
from dataclasses import dataclass, field
from pathlib import Path
from typing import Self

import cv2
import numpy as np

from lanetrack.birdseye import TELEMETRY_ROW_STEP, Birdseye, build_birdseye, quad_rows, x_at_rows
from lanetrack.camera import camera_for
from lanetrack.config import LanetrackConfig
from lanetrack.heap import keep_frame_buffers_in_heap
from lanetrack.line import LaneEstimate, LaneTracker
from lanetrack.overlay import Hud, boundary_curves, draw_lane, minimap, place_minimap
from lanetrack.search import SearchResult
from lanetrack.video import VideoInfo, read_frames
from lanetrack.workers import Job, PrepareWorkers, SharedFrames, WorkerUsage, prepare_mask

FPS_SMOOTHING = 0.1  # weight of the newest frame in the HUD's FPS
PREPARE_AHEAD = 3  # frames warped and thresholded ahead of the tracker (bounds memory and latency)
# A thread back from a pipe or an OpenCV call waits for the GIL until the running one yields it;
# Python's 5 ms default stalls the video reader and writer threads behind 1-5 ms stages.
GIL_SWITCH_INTERVAL_S = 0.0002
STAGES = ("warp", "threshold", "search", "track", "overlay")


@dataclass(frozen=True)
class FrameResult:
    """Everything one frame produced. Images are owned by the result (safe to keep)."""

    index: int
    time_s: float
    frame: np.ndarray
    mask: np.ndarray
    search: SearchResult
    lane: LaneEstimate
    rows: np.ndarray
    left_x: list[float | None]
    right_x: list[float | None]
    annotated: np.ndarray | None  # None when the engine does not draw (telemetry-only runs)
    minimap: np.ndarray | None
    timings_ms: dict[str, float]
    fps: float | None


def usable_cores() -> int:
    """CPU cores this process may run on (its affinity, not the machine's total)."""
    affinity = getattr(os, "sched_getaffinity", None)
    return len(affinity(0)) if affinity else os.cpu_count() or 1


@dataclass
class _Frame:
    """One frame on its way through the stages (filled in stage by stage; engine-internal)."""

    index: int
    time_s: float
    frame: np.ndarray
    timings_ms: dict[str, float] = field(default_factory=dict)
    mask: np.ndarray | None = None
    search: SearchResult | None = None
    lane: LaneEstimate | None = None
    curves: tuple[np.ndarray, np.ndarray] | None = None
    fps: float | None = None

    def timed(self, stage: str, started: float) -> float:
        """Record `stage` as having run from `started` until now; returns now."""
        now = time.perf_counter()
        self.timings_ms[stage] = (now - started) * 1e3
        return now


@dataclass
class _Queued:
    """A frame waiting for its turn: on a worker (`job`), or here, perhaps prepared early
    (`ready`) while this thread waited for a worker."""

    frame: np.ndarray
    index: int
    job: Job | None
    ready: Future[_Frame] | None = None


class LaneEngine:
    """Runs the pipeline on the frames of one video (call `reset()` before reusing it).

    Three steps per frame: prepare (warp + threshold; no state, so frames can be prepared ahead
    and elsewhere), track (search + tracker; in frame order, it carries the lane from frame to
    frame) and draw (overlay; skipped with `draw=False` when only the telemetry is wanted).
    `process` runs them on the calling thread. `run` spreads them over `threads` cores (default:
    the usable cores): `threads - 1` worker processes prepare (`lanetrack.workers`; processes,
    not threads, so that prepare does not wait for the GIL), while the calling thread tracks and
    draws, and prepares the frames that find every worker busy. Use the engine as a context
    manager to start the workers once for several runs; otherwise each run starts and stops them.
    """

    def __init__(self, config: LanetrackConfig, info: VideoInfo, *, threads: int | None = None,
                 draw: bool = True) -> None:
        self.config, self.info, self.draw = config, info, draw
        keep_frame_buffers_in_heap()  # this process's frames are reused, not faulted in anew
        self.threads = max(1, threads if threads is not None else usable_cores())
        self.camera = camera_for(config, info.size)
        self.birdseye: Birdseye = build_birdseye(self.camera, config.perspective)
        self.tracker = LaneTracker(self.birdseye, config.search, config.tracking)
        self.rows = quad_rows(config.perspective, info.height, TELEMETRY_ROW_STEP)
        self._undistort_maps = self.camera.undistort_maps() if config.overlay.canvas == "undistorted" else None
        self.hud = Hud(config.overlay.hud_refresh_frames)
        self._fps: float | None = None
        self._last_tracked: float | None = None
        self._workers: PrepareWorkers | None = None
        self.frame_shape = (info.height, info.width, 3)  # what every input frame must be

    def reset(self) -> None:
        self.tracker.reset()
        self.hud.reset()
        self._fps = self._last_tracked = None

    def __enter__(self) -> Self:
        """Start the prepare workers now (when `threads` > 1), for every run until `close`."""
        if self.threads > 1 and self._workers is None:
            self._workers = self._start_workers()
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def close(self) -> None:
        """Stop the prepare workers, if any are running."""
        if self._workers is not None:
            self._workers.close()
            self._workers = None

    def worker_usage(self) -> list[WorkerUsage]:
        """CPU and memory of the running prepare workers (none outside a `with` block)."""
        return self._workers.usage() if self._workers is not None else []

    def _start_workers(self) -> PrepareWorkers:
        return PrepareWorkers(self.config, self.info.size, self.birdseye.work_size, self.threads - 1,
                              slots=PREPARE_AHEAD + 1)

    def process(self, frame: np.ndarray, index: int, time_s: float | None = None) -> FrameResult:
        """One frame through all stages on this thread (frames must come in order)."""
        return self._draw(self._track(self._prepare(frame, index, time_s)))

    def run(self, frames: Iterable[np.ndarray]) -> Iterator[FrameResult]:
        """Results of `frames` in order, prepared up to PREPARE_AHEAD ahead by the workers when
        `threads` > 1. Frames of a `SharedFrames` block reach the workers without a copy.

        Meanwhile Python switches threads every GIL_SWITCH_INTERVAL_S (the video reader and
        writer threads get the GIL back promptly after their pipe I/O), and OpenCV runs one
        thread per call (its own splitting of small images costs more than it saves once the
        stages use the cores)."""
        switch_interval, opencv_threads = sys.getswitchinterval(), cv2.getNumThreads()
        sys.setswitchinterval(GIL_SWITCH_INTERVAL_S)
        try:
            if self.threads == 1:
                for index, frame in enumerate(frames):
                    yield self.process(frame, index)
            else:
                cv2.setNumThreads(1)
                yield from self._run_overlapped(frames)
        finally:
            sys.setswitchinterval(switch_interval)
            cv2.setNumThreads(opencv_threads)

    def _run_overlapped(self, frames: Iterable[np.ndarray]) -> Iterator[FrameResult]:
        own_workers = self._workers is None
        workers = self._start_workers() if own_workers else self._workers
        shared = frames if isinstance(frames, SharedFrames) else None
        queued: deque[_Queued] = deque()
        try:
            for index, frame in enumerate(frames):
                # a frame of the wrong shape stays here: `_prepare` raises for it in its turn
                job = workers.submit(frame, shared, index) if frame.shape == self.frame_shape else None
                queued.append(_Queued(frame, index, job))
                if len(queued) > PREPARE_AHEAD:
                    yield self._finish(queued, workers)
            while queued:
                yield self._finish(queued, workers)
        finally:
            if own_workers:
                workers.close()
            else:
                workers.drain()

    def _finish(self, queued: deque[_Queued], workers: PrepareWorkers) -> FrameResult:
        """Track and draw the oldest queued frame. While its worker is not done with it, this
        thread prepares the later frames that are left to it, instead of waiting."""
        head = queued.popleft()
        if head.job is None:
            work = head.ready.result() if head.ready is not None else self._prepare(head.frame, head.index)
        else:
            while not workers.done(head.job):
                later = next((entry for entry in queued if entry.job is None and entry.ready is None), None)
                if later is None:
                    break
                later.ready = self._prepared_early(later)
            work = _Frame(head.index, head.index / self.info.fps, head.frame)
            work.mask = workers.collect(head.job, work.timings_ms)
        return self._draw(self._track(work))

    def _prepared_early(self, entry: _Queued) -> Future[_Frame]:
        """`_prepare` before the frame's turn, as a done future: its error waits for that turn."""
        future: Future[_Frame] = Future()
        try:
            future.set_result(self._prepare(entry.frame, entry.index))
        except Exception as error:  # noqa: BLE001 - re-raised in frame order by `result()`
            future.set_exception(error)
        return future

    def _prepare(self, frame: np.ndarray, index: int, time_s: float | None = None) -> _Frame:
        if frame.shape != self.frame_shape:
            raise ValueError(f"frame {index} has shape {frame.shape}, expected {self.info.height}x{self.info.width}x3")
        work = _Frame(index, index / self.info.fps if time_s is None else time_s, frame)
        work.mask = prepare_mask(self.birdseye, self.config.threshold, frame, work.timings_ms)
        return work

    def _track(self, work: _Frame) -> _Frame:
        started = time.perf_counter()
        work.search = self.tracker.search(work.mask)
        started = work.timed("search", started)
        work.lane = self.tracker.update(work.search)
        if work.lane.detected:
            work.curves = boundary_curves(self.birdseye, work.lane.left, work.lane.right, "input")
        done = work.timed("track", started)
        if self._last_tracked is not None:  # frames per second through the tracker, the loop's pace
            rate = 1.0 / max(done - self._last_tracked, 1e-6)
            self._fps = rate if self._fps is None else (1 - FPS_SMOOTHING) * self._fps + FPS_SMOOTHING * rate
        self._last_tracked, work.fps = done, self._fps
        return work

    def _draw(self, work: _Frame) -> FrameResult:
        started = time.perf_counter()
        annotated, view = self._annotate(work) if self.draw else (None, None)
        work.timed("overlay", started)
        left_x, right_x = self._boundaries(work.curves)
        return FrameResult(
            index=work.index, time_s=work.time_s,
            frame=work.frame, mask=work.mask, search=work.search, lane=work.lane,
            rows=self.rows, left_x=left_x, right_x=right_x, annotated=annotated, minimap=view,
            timings_ms=work.timings_ms, fps=work.fps,
        )

    def _boundaries(self, curves: tuple[np.ndarray, np.ndarray] | None) -> tuple[list, list]:
        """Boundary x at the telemetry rows, in input-image pixels (None where unknown)."""
        if curves is None:
            unknown = [None] * len(self.rows)
            return unknown, list(unknown)
        return x_at_rows(curves[0], self.rows), x_at_rows(curves[1], self.rows)

    def draw_minimap(self, mask: np.ndarray, search: SearchResult, lane: LaneEstimate) -> np.ndarray:
        """The bird's-eye search view of one frame at the configured width (the overlay's inset,
        and the Rerun view when the overlay has it switched off)."""
        return minimap(mask, self.birdseye, search, lane, self.config.overlay.minimap_width)

    def _annotate(self, work: _Frame) -> tuple[np.ndarray, np.ndarray | None]:
        cfg, lane, curves = self.config.overlay, work.lane, work.curves
        if self._undistort_maps is not None:
            image = cv2.remap(work.frame, *self._undistort_maps, cv2.INTER_LINEAR)
            if curves is not None:
                curves = boundary_curves(self.birdseye, lane.left, lane.right, "undistorted")
        else:
            image = work.frame.copy()
        if curves is not None:
            draw_lane(image, *curves, cfg)
        view = self.draw_minimap(work.mask, work.search, lane) if cfg.minimap else None
        if cfg.hud:
            self.hud.draw(image, lane, work.fps)
        if view is not None:
            place_minimap(image, view)
        return image, view


def run_video(path: Path | str, config: LanetrackConfig, limit: int | None = None, *,
              draw: bool = True) -> Iterator[FrameResult]:
    """Process a video file from the start with a fresh engine (`draw=False`: telemetry only,
    no overlay is drawn)."""
    info, frames = read_frames(path, limit=limit)
    engine = LaneEngine(config, info, draw=draw)
    try:
        yield from engine.run(frames)
    finally:
        frames.close()
