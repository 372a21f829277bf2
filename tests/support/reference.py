"""Reference telemetry that pins the pipeline's results, and the synthetic clip the tests draw.

Optimizations must not move the lane boundaries: tests/integration/test_regression.py compares
them with tests/data/reference_telemetry_<case>.jsonl, which scripts/make_reference.py writes
from the cases here. Regenerate only when a change of results is meant.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from lanetrack.config import CONFIG_DIR, LanetrackConfig, PerspectiveConfig, load_config
from lanetrack.engine.pipeline import Pipeline
from lanetrack.engine.session import track
from lanetrack.frame import FrameResult
from lanetrack.io.video import VideoInfo
from lanetrack.sources.files import frames_in_memory
from lanetrack.synth.renderer import renderer_for
from lanetrack.synth.scenarios import SAMPLE_SCENARIO, scenario
from tests.support.paths import TEST_DATA_DIR, UDACITY_CLIP

REFERENCE_DIR = TEST_DATA_DIR
FIELDS = ("frame", "rows", "left_x", "right_x")

# The synthetic clip: a lane drawn in the bird's-eye canvas of the default perspective, warped
# into the camera view, bending and drifting over the clip, the right line dashed and moving.
SYNTHETIC_FRAMES = 40
SYNTHETIC_FPS = 25.0
SYNTHETIC_SEED = 6
ROAD_GRAY = 95
SKY_BGR = (205, 180, 150)
YELLOW_BGR, WHITE_BGR = (0, 210, 235), (235, 235, 235)
LINE_WIDTH_PX = 22  # canvas px
DASH_PERIOD_PX, DASH_LENGTH_PX, DASH_SPEED_PX = 180, 90, 35
BEND_PX = 90  # peak x shift of the lines at the top of the canvas
DRIFT_PX = 20  # peak sideways drift of the whole lane
CYCLE_FRAMES = 600  # frames of one bend-and-drift cycle: real roads change curvature slowly
NOISE_LEVEL = 8  # +- grey levels of per-pixel noise
SYNTHETIC_YM_PER_PX = 30 / 720  # an ideal camera cannot derive it; the classic Udacity figure
SYNTH_SIZE, SYNTH_DURATION_S = (640, 360), 1.0  # lanetrack.synth.renderer's clip: the preset's work resolution


# Built-in defaults with no calibration: the ideal-camera path.
SYNTHETIC_CONFIG = LanetrackConfig(perspective=PerspectiveConfig(ym_per_px=SYNTHETIC_YM_PER_PX))


def _polyline(xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    return np.stack([xs, ys], axis=1).round().astype(np.int32)


def _draw_canvas(index: int, config: PerspectiveConfig) -> np.ndarray:
    width, height = config.size
    canvas = np.full((height, width, 3), ROAD_GRAY, np.uint8)
    phase = 2 * np.pi * index / CYCLE_FRAMES
    ys = np.arange(height, dtype=np.float64)
    shift = BEND_PX * np.cos(phase) * ((height - ys) / height) ** 2 + DRIFT_PX * np.sin(2 * phase)
    left, right = config.dst[0][0] + shift, config.dst[3][0] + shift
    cv2.polylines(canvas, [_polyline(left, ys)], False, YELLOW_BGR, LINE_WIDTH_PX)
    offset = index * DASH_SPEED_PX % DASH_PERIOD_PX
    for start in range(offset - DASH_PERIOD_PX, height, DASH_PERIOD_PX):
        dash = slice(max(start, 0), min(start + DASH_LENGTH_PX, height))
        if dash.stop - dash.start > 1:
            cv2.polylines(canvas, [_polyline(right[dash], ys[dash])], False, WHITE_BGR, LINE_WIDTH_PX)
    return canvas


def synthetic_frames(count: int = SYNTHETIC_FRAMES, *,
                     seed: int = SYNTHETIC_SEED) -> tuple[VideoInfo, list[np.ndarray]]:
    """Camera-view BGR frames (the default perspective's reference size) of a drawn lane, in memory.

    Kept in memory rather than encoded, so the pinned results do not depend on the codec.
    """
    config = SYNTHETIC_CONFIG.perspective
    size = config.reference_size
    to_camera = cv2.getPerspectiveTransform(np.float32(config.dst), np.float32(config.src))
    rng = np.random.default_rng(seed)
    frames = []
    for index in range(count):
        view = cv2.warpPerspective(_draw_canvas(index, config), to_camera, size, flags=cv2.INTER_LINEAR,
                                   borderMode=cv2.BORDER_CONSTANT, borderValue=SKY_BGR)
        noise = rng.integers(-NOISE_LEVEL, NOISE_LEVEL + 1, view.shape, dtype=np.int16)
        frames.append(np.clip(view + noise, 0, 255).astype(np.uint8))
    return VideoInfo(size[0], size[1], SYNTHETIC_FPS, count), frames


def boundary_records(results: Iterable[FrameResult]) -> list[dict[str, Any]]:
    """The pinned part of each frame's telemetry: the boundary x at the telemetry rows."""
    return [{key: record[key] for key in FIELDS} for record in (result.record.to_dict() for result in results)]


def udacity_records() -> list[dict[str, Any]]:
    """The calibrated path: the Udacity preset on the real clip, every frame."""
    return boundary_records(track(UDACITY_CLIP, load_config(CONFIG_DIR / "udacity.toml")))


def synth_records() -> list[dict[str, Any]]:
    """The calibrated path on generated frames: the Udacity preset on lanetrack.synth.renderer's sample
    scene (lens included), rendered in memory."""
    config = load_config("udacity")
    scene = scenario(SAMPLE_SCENARIO, size=SYNTH_SIZE, duration_s=SYNTH_DURATION_S)
    renderer = renderer_for(scene, config)
    images = [renderer.frame(index).image for index in range(scene.frame_count)]
    info = VideoInfo(scene.size[0], scene.size[1], scene.fps, scene.frame_count)
    return boundary_records(Pipeline(config, info).results(frames_in_memory(images, scene.fps)))


def synthetic_records() -> list[dict[str, Any]]:
    """The uncalibrated (ideal camera) path: built-in defaults on the synthetic clip."""
    info, frames = synthetic_frames()
    return boundary_records(Pipeline(SYNTHETIC_CONFIG, info).results(frames_in_memory(frames, info.fps)))


# name -> (input it needs, records): the real case is skipped where the shared data is absent.
CASES: dict[str, tuple[Path | None, Callable[[], list[dict[str, Any]]]]] = {
    "udacity": (UDACITY_CLIP, udacity_records),
    "synthetic": (None, synthetic_records),
    "synth": (None, synth_records),
}


def reference_path(case: str) -> Path:
    return REFERENCE_DIR / f"reference_telemetry_{case}.jsonl"
