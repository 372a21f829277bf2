"""The Hough detector (`detector = "hough"`): straight lane lines in the camera image, smoothed;
the quick option for a camera that has no preset yet.

Prepare (no state, like the threshold stage it replaces): the edge mask of
lanetrack.stages.hough_lines, of the input frame's size. Detect: that module's one line
x = b y + c per side, in input pixels, extrapolated and smoothed over frames (exponential
average). A side with no segments holds its last line for `hold_frames` frames (source
"predicted").

Its fits are in the preset's bird's-eye canvas, as the tracker's: each image line is
undistorted and mapped through the preset's homography, where a straight line stays a straight
line, x = B y + C (fit (0, B, C)). So the telemetry, overlay, video and Rerun code are shared,
the drawn lines land back on the image lines whatever the preset, the curvature is 0 and the
radius at the cap. Offset and width are in meters from the preset's scales: right only when the
preset fits the camera.
"""

from __future__ import annotations

import math
import time
from dataclasses import replace

import cv2
import numpy as np

from lanetrack.config import HoughConfig, TrackingConfig
from lanetrack.frame import LaneEstimate, LineFit, LinePixels, SearchResult, Side, Source
from lanetrack.geometry.birdseye import TELEMETRY_ROW_STEP, Birdseye
from lanetrack.geometry.measure import measure_lane
from lanetrack.stages.hough_lines import SIDES, edge_mask, line_segments, side_lines

EMPTY = LinePixels(np.empty(0, np.float32), np.empty(0, np.float32))
LINE_SAMPLES = 8  # points along an image line that are undistorted to carry it into the canvas
HORIZON_GAP = 0.03  # of the height: lines are given no nearer the preset's horizon (the canvas's infinity)
ROW_MARGIN = 0.01  # of the height: the drawn lines start this far above the first reported row


def canvas_line(birdseye: Birdseye, line: np.ndarray, rows: tuple[float, float]) -> np.ndarray | None:
    """The canvas fit (0, B, C) of the image line x = b y + c (input pixels) between `rows`: its
    points undistorted, the least-squares line through them carried by the homography (lines map
    to lines). None when it runs along the canvas rows (no x = f(y) form)."""
    y = np.linspace(*rows, LINE_SAMPLES)
    undistorted = birdseye.camera.undistort_points(np.column_stack([line[0] * y + line[1], y]))
    b, c = np.polyfit(undistorted[:, 1], undistorted[:, 0], 1)
    # x - b y - c = 0 in the undistorted image; a line l maps as H^-T l
    a_c, b_c, c_c = birdseye.undistorted_from_canvas.T @ np.array([1.0, -b, -c])
    if abs(a_c) < 1e-9 * np.hypot(a_c, b_c):
        return None
    return np.array([0.0, -b_c / a_c, -c_c / a_c])


def reach(birdseye: Birdseye, config: HoughConfig, step: int) -> tuple[Birdseye, np.ndarray]:
    """The bird's-eye stage with its curve rows reaching up to the region of interest's top (the
    lines are extrapolated up to it, above the preset's quad when that is lower), and the input
    rows the telemetry gives them at, every `step` from there (on the grid of `step`, as the
    truth's). The canvas ends at the preset's horizon, so they stop HORIZON_GAP below it."""
    w, h = birdseye.camera.size
    top = config.roi_top * h
    far = birdseye.undistorted_from_canvas[:, 1]  # the canvas's y axis at infinity: the horizon's point
    if abs(far[2]) > 1e-12 * np.linalg.norm(far):
        top = max(top, far[1] / far[2] + HORIZON_GAP * h)
    first = math.ceil(top / step) * step
    above = np.array([[[w / 2, first - ROW_MARGIN * h]]])
    canvas_top = float(cv2.perspectiveTransform(above, birdseye.canvas_from_undistorted)[0, 0, 1])
    curve_rows = (min(canvas_top, birdseye.curve_rows[0]), birdseye.curve_rows[1])
    return replace(birdseye, curve_rows=curve_rows), np.arange(first, h, step)


class HoughDetector:
    """Hough lines per frame in the image, smoothed, given in the canvas: a
    `lanetrack.engine.detectors.Detector`. Its mask is the input frame's edges (input size), its
    `birdseye` the preset's with the curve rows reaching up to the region of interest (`reach`)."""

    def __init__(self, birdseye: Birdseye, config: HoughConfig, tracking: TrackingConfig) -> None:
        self.birdseye, self.rows = reach(birdseye, config, TELEMETRY_ROW_STEP)
        self.config, self.tracking = config, tracking
        self.size = self.mask_size = birdseye.camera.size
        self.found_rows = (config.roi_top * self.size[1], float(self.size[1]))  # where lines are found
        self.reset()

    def prepare(self, image: np.ndarray) -> tuple[np.ndarray, dict[str, float]]:
        """The frame's edge mask, timed as "threshold" ("warp" is 0: nothing is warped)."""
        started = time.perf_counter()
        mask = edge_mask(image, self.config)
        return mask, {"warp": 0.0, "threshold": (time.perf_counter() - started) * 1e3}

    def canvas_mask(self, mask: np.ndarray) -> np.ndarray:
        return self.birdseye.warp(mask)

    def reset(self) -> None:
        self._lines: dict[Side, np.ndarray | None] = dict.fromkeys(SIDES)
        self._held = dict.fromkeys(SIDES, 0)

    def search(self, mask: np.ndarray) -> SearchResult:
        """This frame's line a side, as measured near the smoothed line of the side when there is
        one (image lines; canvas fits in the result)."""
        near = {side: None if line is None else self._image_line(line) for side, line in self._lines.items()}
        found = side_lines(line_segments(mask, self.config, self.size[1]), self.size, self.config, near)
        fits = {side: None if line is None else self._fit(line) for side, line in found.items()}
        return SearchResult("hough", fits["left"], fits["right"], EMPTY, EMPTY)

    def _image_line(self, canvas_line: np.ndarray) -> np.ndarray:
        """x = b y + c in input pixels through the canvas line x = B y + C's ends."""
        y = np.array(self.birdseye.curve_rows)
        ends = self.birdseye.canvas_to_input(np.column_stack([canvas_line[0] * y + canvas_line[1], y]))
        (x1, y1), (x2, y2) = ends
        b = (x2 - x1) / (y2 - y1)
        return np.array([b, x1 - b * y1])

    def _fit(self, line: np.ndarray) -> LineFit | None:
        coeffs = canvas_line(self.birdseye, line, self.found_rows)
        return None if coeffs is None else LineFit(coeffs, 0.0, 0.0, float(self.birdseye.canvas_size[1]))

    def update(self, search: SearchResult) -> LaneEstimate:
        events = []
        measured = {}
        for side in SIDES:
            fit = search.fit(side)
            previous = self._lines[side]
            if fit is not None:
                line = fit.coeffs[1:]
                smooth = self.config.smoothing
                self._lines[side] = line if previous is None else smooth * previous + (1 - smooth) * line
                self._held[side] = 0
                measured[side] = True
            else:
                measured[side] = False
                if previous is not None:
                    self._held[side] += 1
                    if self._held[side] > self.config.hold_frames:
                        self._lines[side] = None
                        events.append(f"{side} line lost")
        left, right = (None if (kept := self._lines[s]) is None else np.array([0.0, *kept]) for s in SIDES)
        if left is None or right is None:
            return LaneEstimate("none", left, right, None, 0.0, (measured["left"], measured["right"]), tuple(events),
                                confident=False)
        b = self.birdseye
        measurement = measure_lane(left, right, b.vehicle_point, b.canvas_size[1], b.xm_per_px, b.ym_per_px)
        source: Source = "hough" if all(measured.values()) else "predicted"
        confidence = float(np.mean([0.5 ** self._held[s] for s in SIDES]))
        low, high = self.tracking.lane_width_m
        if not low <= measurement.lane_width_m <= high:
            confidence *= 0.5
        return LaneEstimate(source, left, right, measurement, confidence,
                            (measured["left"], measured["right"]), tuple(events),
                            confident=confidence >= self.tracking.min_confidence)
