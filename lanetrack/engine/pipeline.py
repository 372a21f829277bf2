"""The sequential pipeline: one video's state (camera maps, lane detector) turning each source
`Frame` into a typed `FrameResult`, without drawing.

Per frame: prepare (the detector's stateless half: for the tracker, undistort + bird's-eye warp,
then threshold; so frames can be prepared ahead and elsewhere, see `lanetrack.engine.runner`),
detect (search the mask, then track: the detector carries the lane from frame to frame, so
frames go in order) and measure (the boundaries at the telemetry rows, in input pixels). Each
stage returns its milliseconds, and the result carries them.
"""

from __future__ import annotations

import time
from collections.abc import Iterable, Iterator

import numpy as np

from lanetrack.config import LanetrackConfig
from lanetrack.engine.detectors import Prepared, detector_for, warm_up_detector
from lanetrack.frame import Frame, FrameResult
from lanetrack.geometry.birdseye import boundary_curves, build_birdseye, x_at_rows
from lanetrack.geometry.camera import camera_for
from lanetrack.io.video import VideoInfo


class Pipeline:
    """Runs the stages on the frames of one video, in order (call `reset()` to start a video
    again). `results(frames)` is the whole sequential run; `prepare` and `detect` are its two
    halves, for a runner that prepares frames elsewhere. The detector is the one `config.detector`
    names (`lanetrack.engine.detectors`), warmed up when built; `birdseye`, `rows` and `mask_size`
    are its."""

    def __init__(self, config: LanetrackConfig, info: VideoInfo) -> None:
        self.config, self.info = config, info
        self.camera = camera_for(config, info.size)
        self.detector = detector_for(config, build_birdseye(self.camera, config.perspective), info)
        self.birdseye, self.rows = self.detector.birdseye, self.detector.rows
        self.mask_size = self.detector.mask_size
        self.frame_shape = (info.height, info.width, 3)  # what every input frame must be
        warm_up_detector(config, self.detector, info)  # before any clock starts: frame 0 pays no start-up

    def reset(self) -> None:
        self.detector.reset()

    def results(self, frames: Iterable[Frame]) -> Iterator[FrameResult]:
        for frame in frames:
            yield self.process(frame)

    def process(self, frame: Frame) -> FrameResult:
        return self.detect(frame, *self.prepare(frame))

    def prepare(self, frame: Frame) -> Prepared:
        """The frame's mask and the ms of the stages that made it (the detector's `prepare`)."""
        if frame.image.shape != self.frame_shape:
            raise ValueError(f"frame {frame.index} has shape {frame.image.shape},"
                             f" expected {self.info.height}x{self.info.width}x3")
        return self.detector.prepare(frame.image)

    def detect(self, frame: Frame, mask: np.ndarray, prepare_ms: dict[str, float]) -> FrameResult:
        """Search and track a prepared frame, and measure its boundaries (frames in order);
        `prepare_ms` are the stage times of its mask."""
        started = time.perf_counter()
        search = self.detector.search(mask)
        searched = time.perf_counter()
        lane = self.detector.update(search)
        if lane.left is not None and lane.right is not None:  # detected
            boundaries = boundary_curves(self.birdseye, lane.left, lane.right, "input")
            left_x, right_x = (x_at_rows(curve, self.rows) for curve in boundaries)
        else:
            boundaries, left_x, right_x = None, [None] * len(self.rows), [None] * len(self.rows)
        timings_ms = {**prepare_ms, "search": (searched - started) * 1e3, "track": (time.perf_counter() - searched) * 1e3}
        return FrameResult(
            index=frame.index, time_s=frame.time_s, arrival_s=frame.arrival_s, frame=frame.image,
            mask=mask, search=search, lane=lane, boundaries=boundaries, rows=self.rows,
            left_x=left_x, right_x=right_x, timings_ms=timings_ms, events=frame.events,
        )
