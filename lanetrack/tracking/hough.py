"""The Hough detector (`detector = "hough"`): straight lane lines in the camera image, smoothed;
the quick option for a camera that has no preset yet, and the segment finder `lanetrack setup`
uses (one copy of the edges and segments for both).

Prepare (no state, like the threshold stage it replaces): the frame's brightness (the brightest
channel: yellow paint is as bright there as white), Canny edges, and a region of interest, a
trapezoid from the frame's own size (`[hough]` roi_*). The mask has the input frame's size.

Detect: probabilistic Hough segments slanted like lane lines (sizes relative to the frame
height), split into left and right by the sign of their slope (a left line rises to the right
in the image), averaged (weighted by length, after dropping segments far from the side's line
of the frame before, or from the side's median) into one line x = b y + c each in input
pixels, extrapolated and smoothed over frames (exponential average). A side with no segments holds its last line for `hold_frames` frames
(source "predicted").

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
from functools import lru_cache

import cv2
import numpy as np

from lanetrack.config import HoughConfig, TrackingConfig
from lanetrack.frame import LaneEstimate, LineFit, LinePixels, SearchResult, Side, Source
from lanetrack.geometry.birdseye import TELEMETRY_ROW_STEP, Birdseye
from lanetrack.geometry.measure import measure_lane

SIDES: tuple[Side, Side] = ("left", "right")
EMPTY = LinePixels(np.empty(0, np.float32), np.empty(0, np.float32))
LINE_SAMPLES = 8  # points along an image line that are undistorted to carry it into the canvas
HORIZON_GAP = 0.03  # of the height: lines are given no nearer the preset's horizon (the canvas's infinity)
MIN_GROUP_SHARE = 0.1  # of a side's segment length: a group of segments this strong is a line
ROW_MARGIN = 0.01  # of the height: the drawn lines start this far above the first reported row


def brightness(frame: np.ndarray) -> np.ndarray:
    """The brightest of a BGR frame's channels, per pixel."""
    return cv2.max(cv2.max(frame[..., 0], frame[..., 1]), frame[..., 2])


def edges(gray: np.ndarray, config: HoughConfig) -> np.ndarray:
    """Canny edges of a one-channel image, after a 5x5 blur (so asphalt grain gives none)."""
    return cv2.Canny(cv2.GaussianBlur(gray, (5, 5), 0), *config.canny)


@lru_cache(maxsize=4)
def roi_stencil(size: tuple[int, int], config: HoughConfig) -> np.ndarray:
    """The region of interest (255 inside) for frames of `size` (w, h): a trapezoid from the
    bottom row up to config.roi_top, centred, its edges config.roi_bottom_width and roi_top_width wide."""
    w, h = size
    top = config.roi_top * h
    half_top, half_bottom = config.roi_top_width * w / 2, config.roi_bottom_width * w / 2
    corners = np.array([[w / 2 - half_bottom, h], [w / 2 - half_top, top], [w / 2 + half_top, top],
                        [w / 2 + half_bottom, h]])
    stencil = np.zeros((h, w), np.uint8)
    cv2.fillPoly(stencil, [np.round(corners).astype(np.int32)], 255)
    stencil.flags.writeable = False
    return stencil


def edge_mask(frame: np.ndarray, config: HoughConfig) -> np.ndarray:
    """The edges of one input frame inside the region of interest (input size)."""
    h, w = frame.shape[:2]
    return cv2.bitwise_and(edges(brightness(frame), config), roi_stencil((w, h), config))


def line_segments(edge_image: np.ndarray, config: HoughConfig, height: int) -> np.ndarray:
    """HoughLinesP segments (N, 4: x1, y1, x2, y2) of an edge image, slanted between
    config.min_angle_deg and max_angle_deg from horizontal; sizes are shares of `height`, the frame's
    (the edge image may be a band of it)."""
    found = cv2.HoughLinesP(edge_image, 1, np.pi / 180, max(10, round(config.votes * height)),
                            minLineLength=max(8, round(config.min_length * height)),
                            maxLineGap=max(2, round(config.max_gap * height)))
    if found is None:
        return np.empty((0, 4))
    segments = found.reshape(-1, 4).astype(np.float64)
    dx, dy = segments[:, 2] - segments[:, 0], segments[:, 3] - segments[:, 1]
    slant = np.degrees(np.arctan2(np.abs(dy), np.abs(dx)))
    return segments[(slant >= config.min_angle_deg) & (slant <= config.max_angle_deg)]


def side_lines(segments: np.ndarray, size: tuple[int, int], config: HoughConfig,
               near: dict[Side, np.ndarray | None] | None = None) -> dict[Side, np.ndarray | None]:
    """One line (b, c) of x = b y + c per side, in the segments' pixels, for frames of `size`.

    Left segments fall to the left going down (dx/dy < 0) and lie in the left half, right ones
    the mirror. Each side's line is the length-weighted mean of its segments whose lines cross
    the bottom row within config.spread (share of the width) of a reference there, so a stray (a
    car's edge, the road's edge, an adjacent lane's line) does not pull it: the side's line in
    `near` (last frame's) when given, otherwise the innermost strong group of segments. Without
    `near`, kept segments shorter in all than two shortest segments (the two edges of a paint
    stripe) are no line: one stray edge would otherwise start a line that `near` then holds on to."""
    out: dict[Side, np.ndarray | None] = dict.fromkeys(SIDES)
    if not len(segments):
        return out
    w, h = size
    dx, dy = segments[:, 2] - segments[:, 0], segments[:, 3] - segments[:, 1]
    slope = dx / dy  # segments are never horizontal here: line_segments keeps slanted ones
    intercept = segments[:, 0] - slope * segments[:, 1]
    at_bottom = slope * h + intercept
    length = np.hypot(dx, dy)
    middle_x = (segments[:, 0] + segments[:, 2]) / 2
    sides: tuple[tuple[Side, np.ndarray], ...] = (("left", (slope < 0) & (middle_x < w / 2)),
                                                  ("right", (slope > 0) & (middle_x >= w / 2)))
    for side, on_side in sides:
        if not on_side.any():
            continue
        xs, weights = at_bottom[on_side], length[on_side]
        previous = None if near is None else near[side]
        if previous is not None:
            reference = previous[0] * h + previous[1]
        else:
            reference = _innermost(xs, weights, config.spread * w, inner_is_right=side == "left")
        keep = np.abs(xs - reference) < config.spread * w
        if keep.any() and (previous is not None or weights[keep].sum() >= 2 * config.min_length * h):
            kept = weights[keep]
            out[side] = np.array([np.average(slope[on_side][keep], weights=kept),
                                  np.average(intercept[on_side][keep], weights=kept)])
    return out


def frame_lines(frame: np.ndarray, config: HoughConfig) -> dict[Side, np.ndarray | None]:
    """One frame's line a side (x = b y + c in its pixels) as the detector measures it before any
    smoothing: what `lanetrack setup` falls back on."""
    h, w = frame.shape[:2]
    return side_lines(line_segments(edge_mask(frame, config), config, h), (w, h), config)


def _innermost(xs: np.ndarray, weights: np.ndarray, gap: float, inner_is_right: bool) -> float:
    """Where the innermost group (nearest the car) of one side's bottom crossings `xs` is: the
    crossings split into groups at gaps wider than `gap`, of the groups with MIN_GROUP_SHARE of
    the side's length the one nearest the middle. The ego lane's line is the first line beside
    the car, a dashed one often shorter in view than the solid road edge beyond it."""
    order = np.argsort(xs)
    xs, weights = xs[order], weights[order]
    groups = np.split(np.arange(len(xs)), np.flatnonzero(np.diff(xs) > gap) + 1)
    strong = [g for g in groups if weights[g].sum() >= MIN_GROUP_SHARE * weights.sum()]
    group = strong[-1] if inner_is_right else strong[0]
    return float(np.average(xs[group], weights=weights[group]))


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
            return LaneEstimate("none", left, right, None, 0.0, (measured["left"], measured["right"]), tuple(events))
        b = self.birdseye
        measurement = measure_lane(left, right, b.vehicle_point, b.canvas_size[1], b.xm_per_px, b.ym_per_px)
        source: Source = "hough" if all(measured.values()) else "predicted"
        confidence = float(np.mean([0.5 ** self._held[s] for s in SIDES]))
        low, high = self.tracking.lane_width_m
        if not low <= measurement.lane_width_m <= high:
            confidence *= 0.5
        return LaneEstimate(source, left, right, measurement, confidence,
                            (measured["left"], measured["right"]), tuple(events))
