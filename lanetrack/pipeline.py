"""The sequential pipeline: one video's state (camera maps, lane detector) turning each source
`Frame` into a typed `FrameResult`, without drawing.

Per frame: prepare (undistort + bird's-eye warp, then threshold: no state, so frames can be
prepared ahead and elsewhere, see `lanetrack.runner`), detect (search the mask, then track: the
detector carries the lane from frame to frame, so frames go in order) and measure (the
boundaries at the telemetry rows, in input pixels). Each stage is timed into the result.
"""

from __future__ import annotations

import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from functools import cached_property
from typing import Protocol

import numpy as np

from lanetrack.birdseye import (
    TELEMETRY_ROW_STEP,
    Birdseye,
    boundary_curves,
    build_birdseye,
    quad_rows,
    x_at_rows,
)
from lanetrack.camera import camera_for
from lanetrack.config import LanetrackConfig
from lanetrack.hough import HoughDetector, edge_mask, reach
from lanetrack.line import LaneEstimate, LaneTracker
from lanetrack.search import SearchResult
from lanetrack.sources import Frame
from lanetrack.telemetry import FrameRecord, frame_record
from lanetrack.threshold import build_lab_tables, prepare_mask
from lanetrack.video import VideoInfo

# Timed per frame: the pipeline's four stages, then "overlay" when the run loop draws.
STAGES = ("warp", "threshold", "search", "track", "overlay")


@dataclass(frozen=True)
class FrameResult:
    """Everything one frame produced. Images are owned by the result (safe to keep)."""

    index: int  # the frame's index in its source
    time_s: float
    arrival_s: float  # when the source produced the frame (perf_counter seconds)
    frame: np.ndarray
    mask: np.ndarray  # the bird's-eye threshold mask at the work scale (Hough: the input frame's edges)
    search: SearchResult
    lane: LaneEstimate
    boundaries: tuple[np.ndarray, np.ndarray] | None  # left and right polylines in input pixels
    rows: np.ndarray  # input rows of the telemetry's boundary samples
    left_x: list[float | None]
    right_x: list[float | None]
    timings_ms: dict[str, float]
    events: tuple[str, ...] = ()  # before this frame: the source's (reconnects), then the loop's (drops)
    # filled in by the run loop (`lanetrack.loop`): its pace, the drawing when it annotates, the
    # frames the source dropped so far and the milliseconds from the frame's arrival to its sinks
    fps: float | None = None
    annotated: np.ndarray | None = None
    minimap: np.ndarray | None = None
    dropped: int = 0
    latency_ms: float | None = None

    @cached_property
    def record(self) -> FrameRecord:
        """The frame's telemetry, built once however many sinks write it."""
        return frame_record(self)


class Detector(Protocol):
    """Maps a prepared frame (its mask, from `prepare_frame`) to a lane estimate, frame after frame."""

    def search(self, mask: np.ndarray) -> SearchResult: ...

    def update(self, search: SearchResult) -> LaneEstimate: ...

    def reset(self) -> None: ...


def detector_for(config: LanetrackConfig, birdseye: Birdseye, fps: float) -> Detector:
    """The detector the config asks for: "tracker" (histogram, sliding windows and look-ahead
    search, then the Kalman tracker; `fps`, the video's frame rate, for its time to line
    crossing) or "hough" (lanetrack.hough: straight lines, smoothed)."""
    if config.detector == "hough":
        return HoughDetector(birdseye, config.hough, config.tracking)
    return LaneTracker(birdseye, config.search, config.tracking, fps)


def prepare_frame(birdseye: Birdseye, config: LanetrackConfig, image: np.ndarray,
                  timings_ms: dict[str, float]) -> np.ndarray:
    """The stateless half of a frame's work, for the configured detector: the bird's-eye
    threshold mask, or the Hough detector's edge mask of the input frame."""
    if config.detector == "hough":
        return edge_mask(image, config.hough, timings_ms)
    return prepare_mask(birdseye, config.threshold, image, timings_ms)


def warm_up(config: LanetrackConfig) -> None:
    """Pay the configured stages' one-time costs of a process now rather than on its first frame
    (a real-time source's frames start to arrive as it opens, and would wait for them)."""
    if config.detector != "hough":
        build_lab_tables()


def mask_size(birdseye: Birdseye, config: LanetrackConfig) -> tuple[int, int]:
    """(w, h) of `prepare_frame`'s masks: the work size, or the input size for the Hough detector."""
    return birdseye.camera.size if config.detector == "hough" else birdseye.work_size


class Pipeline:
    """Runs the stages on the frames of one video, in order (call `reset()` to start a video
    again). `results(frames)` is the whole sequential run; `prepare` and `detect` are its two
    halves, for a runner that prepares frames elsewhere."""

    def __init__(self, config: LanetrackConfig, info: VideoInfo) -> None:
        self.config, self.info = config, info
        self.camera = camera_for(config, info.size)
        self.birdseye = build_birdseye(self.camera, config.perspective)
        self.rows = quad_rows(config.perspective, info.height, TELEMETRY_ROW_STEP)
        if config.detector == "hough":  # its lines reach up to its region of interest
            self.birdseye, self.rows = reach(self.birdseye, config.hough, TELEMETRY_ROW_STEP)
        self.detector = detector_for(config, self.birdseye, info.fps)
        self.frame_shape = (info.height, info.width, 3)  # what every input frame must be
        self.mask_size = mask_size(self.birdseye, config)

    def reset(self) -> None:
        self.detector.reset()

    def results(self, frames: Iterable[Frame]) -> Iterator[FrameResult]:
        for frame in frames:
            yield self.process(frame)

    def process(self, frame: Frame) -> FrameResult:
        timings_ms: dict[str, float] = {}
        return self.detect(frame, self.prepare(frame, timings_ms), timings_ms)

    def prepare(self, frame: Frame, timings_ms: dict[str, float]) -> np.ndarray:
        """The frame's mask, from `prepare_frame` (its stage times go into `timings_ms`)."""
        if frame.image.shape != self.frame_shape:
            raise ValueError(f"frame {frame.index} has shape {frame.image.shape},"
                             f" expected {self.info.height}x{self.info.width}x3")
        return prepare_frame(self.birdseye, self.config, frame.image, timings_ms)

    def detect(self, frame: Frame, mask: np.ndarray, timings_ms: dict[str, float]) -> FrameResult:
        """Search and track a prepared frame, and measure its boundaries (frames in order)."""
        started = time.perf_counter()
        search = self.detector.search(mask)
        searched = time.perf_counter()
        lane = self.detector.update(search)
        if lane.left is not None and lane.right is not None:  # detected
            boundaries = boundary_curves(self.birdseye, lane.left, lane.right, "input")
            left_x, right_x = (x_at_rows(curve, self.rows) for curve in boundaries)
        else:
            boundaries, left_x, right_x = None, [None] * len(self.rows), [None] * len(self.rows)
        timings_ms["search"] = (searched - started) * 1e3
        timings_ms["track"] = (time.perf_counter() - searched) * 1e3
        return FrameResult(
            index=frame.index, time_s=frame.time_s, arrival_s=frame.arrival_s, frame=frame.image,
            mask=mask, search=search, lane=lane, boundaries=boundaries, rows=self.rows,
            left_x=left_x, right_x=right_x, timings_ms=timings_ms, events=frame.events,
        )
