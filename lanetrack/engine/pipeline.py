"""The sequential pipeline: one video's state (camera maps, lane detector) turning each source
`Frame` into a typed `FrameResult`, without drawing.

Per frame: prepare (undistort + bird's-eye warp, then threshold: no state, so frames can be
prepared ahead and elsewhere, see `lanetrack.engine.runner`), detect (search the mask, then track: the
detector carries the lane from frame to frame, so frames go in order) and measure (the
boundaries at the telemetry rows, in input pixels). Each stage is timed into the result.
"""

from __future__ import annotations

import time
from collections.abc import Iterable, Iterator
from typing import Protocol

import numpy as np

from lanetrack.config import LanetrackConfig
from lanetrack.frame import Frame, FrameResult, LaneEstimate, SearchResult
from lanetrack.geometry.birdseye import (
    TELEMETRY_ROW_STEP,
    Birdseye,
    boundary_curves,
    build_birdseye,
    quad_rows,
    x_at_rows,
)
from lanetrack.geometry.camera import camera_for
from lanetrack.io.video import VideoInfo
from lanetrack.stages.threshold import build_lab_tables, prepare_mask
from lanetrack.tracking.hough import HoughDetector, edge_mask, reach
from lanetrack.tracking.lane_tracker import LaneTracker


class Detector(Protocol):
    """Maps a prepared frame (its mask, from `prepare_frame`) to a lane estimate, frame after frame."""

    def search(self, mask: np.ndarray) -> SearchResult: ...

    def update(self, search: SearchResult) -> LaneEstimate: ...

    def reset(self) -> None: ...


def detector_for(config: LanetrackConfig, birdseye: Birdseye, fps: float) -> Detector:
    """The detector the config asks for: "tracker" (histogram, sliding windows and look-ahead
    search, then the Kalman tracker; `fps`, the video's frame rate, for its time to line
    crossing) or "hough" (lanetrack.tracking.hough: straight lines, smoothed)."""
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
