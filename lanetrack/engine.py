"""The frame loop: owns one video's state (camera maps, tracker) and turns each input frame into
a typed `FrameResult` that sinks (MP4 writer, telemetry, Rerun, benchmark) consume.

Stages are called in order and timed individually; the stages themselves hold no state.
"""

from __future__ import annotations

import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from lanetrack.birdseye import Birdseye, build_birdseye, quad_rows, x_at_rows
from lanetrack.camera import CalibrationError, CameraModel
from lanetrack.config import LanetrackConfig
from lanetrack.line import LaneEstimate, LaneTracker
from lanetrack.overlay import boundary_curves, draw_hud, draw_lane, minimap, place_minimap
from lanetrack.search import SearchResult
from lanetrack.threshold import lane_mask
from lanetrack.video import VideoInfo, read_frames

TELEMETRY_ROW_STEP = 10
FPS_SMOOTHING = 0.1  # weight of the newest frame in the HUD's FPS
STAGES = ("warp", "threshold", "search", "track", "overlay")


@dataclass(frozen=True)
class FrameResult:
    """Everything one frame produced. Images are owned by the result (safe to keep)."""

    index: int
    time_s: float
    frame: np.ndarray
    birdseye: np.ndarray
    mask: np.ndarray
    search: SearchResult
    lane: LaneEstimate
    rows: np.ndarray
    left_x: list[float | None]
    right_x: list[float | None]
    annotated: np.ndarray
    minimap: np.ndarray | None
    timings_ms: dict[str, float]
    fps: float | None


def camera_for(config: LanetrackConfig, size: tuple[int, int]) -> CameraModel:
    """The configured camera at this video's size (ideal when uncalibrated)."""
    cfg = config.camera
    if cfg.calibration is None:
        return CameraModel.ideal(size)
    camera = CameraModel.load(cfg.calibration)
    if tuple(camera.size) != tuple(size) and cfg.on_size_mismatch == "error":
        raise CalibrationError(
            f"video is {size[0]}x{size[1]} but the camera was calibrated at {camera.size[0]}x{camera.size[1]}"
            " (set camera.on_size_mismatch = \"scale\" to scale the intrinsics)"
        )
    return camera.scaled_to(size)


class LaneEngine:
    """Runs the pipeline on the frames of one video (call `reset()` before reusing it)."""

    def __init__(self, config: LanetrackConfig, info: VideoInfo) -> None:
        self.config, self.info = config, info
        self.camera = camera_for(config, info.size)
        self.birdseye: Birdseye = build_birdseye(self.camera, config.perspective)
        self.tracker = LaneTracker(self.birdseye, config.search, config.tracking)
        self.rows = quad_rows(config.perspective, info.height, TELEMETRY_ROW_STEP)
        self._undistort_maps = self.camera.undistort_maps() if config.overlay.canvas == "undistorted" else None
        self._fps: float | None = None

    def reset(self) -> None:
        self.tracker.reset()
        self._fps = None

    def process(self, frame: np.ndarray, index: int, time_s: float | None = None) -> FrameResult:
        if frame.shape != (self.info.height, self.info.width, 3):
            raise ValueError(f"frame {index} has shape {frame.shape}, expected {self.info.height}x{self.info.width}x3")
        clock = time.perf_counter
        marks = [clock()]
        birdseye = self.birdseye.warp(frame)
        marks.append(clock())
        mask = lane_mask(birdseye, self.config.threshold, scale=self.birdseye.work_scale)
        marks.append(clock())
        search = self.tracker.search(mask)
        marks.append(clock())
        lane = self.tracker.update(search)
        curves = boundary_curves(self.birdseye, lane.left, lane.right, "input") if lane.detected else None
        left_x, right_x = self._boundaries(curves)
        marks.append(clock())
        annotated, view = self._annotate(frame, mask, search, lane, curves)
        marks.append(clock())
        timings = {stage: (b - a) * 1e3 for stage, a, b in zip(STAGES, marks, marks[1:])}
        elapsed = marks[-1] - marks[0]
        rate = 1.0 / max(elapsed, 1e-6)
        self._fps = rate if self._fps is None else (1 - FPS_SMOOTHING) * self._fps + FPS_SMOOTHING * rate
        return FrameResult(
            index=index,
            time_s=index / self.info.fps if time_s is None else time_s,
            frame=frame, birdseye=birdseye, mask=mask, search=search, lane=lane,
            rows=self.rows, left_x=left_x, right_x=right_x, annotated=annotated, minimap=view,
            timings_ms=timings, fps=self._fps,
        )

    def _boundaries(self, curves: tuple[np.ndarray, np.ndarray] | None) -> tuple[list, list]:
        """Boundary x at the telemetry rows, in input-image pixels (None where unknown)."""
        if curves is None:
            unknown = [None] * len(self.rows)
            return unknown, list(unknown)
        return x_at_rows(curves[0], self.rows), x_at_rows(curves[1], self.rows)

    def _annotate(self, frame: np.ndarray, mask: np.ndarray, search: SearchResult, lane: LaneEstimate,
                  curves: tuple[np.ndarray, np.ndarray] | None) -> tuple[np.ndarray, np.ndarray | None]:
        cfg = self.config.overlay
        if self._undistort_maps is not None:
            image = cv2.remap(frame, *self._undistort_maps, cv2.INTER_LINEAR)
            if curves is not None:
                curves = boundary_curves(self.birdseye, lane.left, lane.right, "undistorted")
        else:
            image = frame.copy()
        if curves is not None:
            draw_lane(image, *curves, cfg)
        view = minimap(mask, self.birdseye, search, lane, cfg.minimap_width) if cfg.minimap else None
        if cfg.hud:
            draw_hud(image, lane, self._fps)
        if view is not None:
            place_minimap(image, view)
        return image, view

    def run(self, frames: Iterable[np.ndarray]) -> Iterator[FrameResult]:
        for index, frame in enumerate(frames):
            yield self.process(frame, index)


def run_video(path: Path | str, config: LanetrackConfig, limit: int | None = None) -> Iterator[FrameResult]:
    """Process a video file from the start with a fresh engine."""
    info, frames = read_frames(path, limit=limit)
    engine = LaneEngine(config, info)
    try:
        yield from engine.run(frames)
    finally:
        frames.close()
