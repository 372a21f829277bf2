"""The lane detector as a strategy: the `Detector` protocol, its two implementations' entry here,
and the registry that picks one by `config.detector`.

A detector does a frame's work in two halves. `prepare` has no state (so frames can be prepared
ahead and elsewhere, `lanetrack.engine.runner`): it turns the input image into a mask of
`mask_size` and returns the ms of its stages ("warp", "threshold"). `search` then `update` carry
the lane from frame to frame, so frames go through them in order. Its fits are in the canvas of
its `birdseye`, the telemetry samples them at its `rows` (input rows), and `canvas_mask` gives
the mini-map its mask in that canvas. Nothing outside this module asks which detector it is.

- "tracker": `SlidingWindowDetector`, the bird's-eye threshold mask (`lanetrack.stages.threshold`),
  histogram, sliding windows and look-ahead search, then the Kalman tracker (`lanetrack.tracking.line`);
- "hough": `lanetrack.tracking.hough.HoughDetector`, straight Hough lines in the camera image,
  smoothed.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from lanetrack.config import LanetrackConfig
from lanetrack.frame import LaneEstimate, SearchResult
from lanetrack.geometry.birdseye import TELEMETRY_ROW_STEP, Birdseye, quad_rows
from lanetrack.io.video import VideoInfo
from lanetrack.stages.threshold import build_lab_tables, prepare_mask
from lanetrack.tracking.hough import HoughDetector
from lanetrack.tracking.lane_tracker import LaneTracker

Prepared = tuple[np.ndarray, dict[str, float]]  # a frame's mask and the ms of the stages that made it


class Detector(Protocol):
    """One video's lane detector: `prepare` each frame (anywhere, any order), then `search` and
    `update` in frame order (`reset` to start the video again)."""

    birdseye: Birdseye  # the geometry of its fits
    rows: np.ndarray  # input rows of the telemetry's boundary samples
    mask_size: tuple[int, int]  # (w, h) of `prepare`'s masks

    def prepare(self, image: np.ndarray) -> Prepared: ...

    def search(self, mask: np.ndarray) -> SearchResult: ...

    def update(self, search: SearchResult) -> LaneEstimate: ...

    def reset(self) -> None: ...

    def canvas_mask(self, mask: np.ndarray) -> np.ndarray:
        """`prepare`'s mask in the bird's-eye canvas at the work scale (what the mini-map shows)."""
        ...


class SlidingWindowDetector(LaneTracker):
    """The bird's-eye threshold mask, searched by sliding windows or the look-ahead band and
    tracked by the Kalman filter of each line (`LaneTracker`)."""

    def __init__(self, config: LanetrackConfig, birdseye: Birdseye, info: VideoInfo) -> None:
        super().__init__(birdseye, config.search, config.tracking, info.fps)
        self.threshold = config.threshold
        self.rows = quad_rows(config.perspective, info.height, TELEMETRY_ROW_STEP)
        self.mask_size = birdseye.work_size

    def prepare(self, image: np.ndarray) -> Prepared:
        return prepare_mask(self.birdseye, self.threshold, image)

    def canvas_mask(self, mask: np.ndarray) -> np.ndarray:
        return mask


def _hough(config: LanetrackConfig, birdseye: Birdseye, info: VideoInfo) -> Detector:
    return HoughDetector(birdseye, config.hough, config.tracking)


def _nothing() -> None:
    pass


@dataclass(frozen=True)
class DetectorKind:
    """One choice of `config.detector`: how a video's detector is built, and the one-time cost
    of its stages in a process (`warm_up`)."""

    build: Callable[[LanetrackConfig, Birdseye, VideoInfo], Detector]
    warm_up: Callable[[], None] = _nothing


# OpenCV builds its BGR->LAB tables on a process's first LAB conversion (the threshold's)
DETECTORS: dict[str, DetectorKind] = {
    "tracker": DetectorKind(SlidingWindowDetector, build_lab_tables),
    "hough": DetectorKind(_hough),
}


def detector_for(config: LanetrackConfig, birdseye: Birdseye, info: VideoInfo) -> Detector:
    """The detector `config` asks for, for a video of `info` (its rate gives the tracker's time
    to line crossing) seen through `birdseye`."""
    return DETECTORS[config.detector].build(config, birdseye, info)


def warm_up_detector(config: LanetrackConfig, detector: Detector, info: VideoInfo) -> None:
    """Pay the one-time costs of `config`'s detector in this process (`warm_up`) and those of its
    first calls (their buffers) on a black frame of the video's size, so the video's first frame
    does not: `prepare` has no state, so the results are the same."""
    warm_up(config)
    detector.prepare(np.zeros((info.height, info.width, 3), np.uint8))


def warm_up(config: LanetrackConfig) -> None:
    """Pay the configured detector's one-time costs of a process now rather than on its first
    frame (a real-time source's frames start to arrive as it opens, and would wait for them)."""
    DETECTORS[config.detector].warm_up()
