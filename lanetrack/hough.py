"""The seed's first lane method as a second detector (`detector = "hough"`): straight lines from
the probabilistic Hough transform, for a quick look at a camera that has no good preset yet.

Prepare (no state, like the threshold stage it replaces): the same fused bird's-eye warp, then
gray, Canny edges and a region of interest (the canvas columns around the dst lines), so the mask
has the work size and shape the runner's shared slots and the mini-map expect.

Detect: HoughLinesP segments steeper than `min_angle_deg` (lane lines run up the canvas; with a
poor preset they still run up at an angle), split into left and right by where they cross the
canvas bottom relative to the vehicle (the image method splits by the sign of the slope: in a
bird's-eye view both lines are near vertical, so the sign says little), averaged (weighted by
length, after dropping segments far from the side's median) into one line x = B y + C each,
extrapolated over the canvas and smoothed over frames (exponential average). A side with no
segments holds its last line for `hold_frames` frames (source "predicted").

The lines are straight in the canvas: fits (0, B, C), so the curvature is 0 and the radius is at
the cap; offset and width are in meters from the preset's scales, as for the tracker.
"""

from __future__ import annotations

import time

import cv2
import numpy as np

from lanetrack.birdseye import Birdseye
from lanetrack.config import HoughConfig, TrackingConfig
from lanetrack.line import LaneEstimate, Source
from lanetrack.measure import measure_lane
from lanetrack.search import LineFit, LinePixels, SearchResult, Side

SIDES: tuple[Side, Side] = ("left", "right")
EMPTY = LinePixels(np.empty(0, np.float32), np.empty(0, np.float32))


def edge_mask(birdseye: Birdseye, cfg: HoughConfig, frame: np.ndarray, timings_ms: dict[str, float]) -> np.ndarray:
    """Warp one input frame and mark its edges inside the region of interest (work resolution),
    recording the ms of both in `timings_ms` as "warp" and "threshold"."""
    started = time.perf_counter()
    warped = birdseye.warp(frame)
    warped_at = time.perf_counter()
    gray = cv2.GaussianBlur(cv2.cvtColor(warped, cv2.COLOR_BGR2GRAY), (5, 5), 0)
    edges = cv2.Canny(gray, *cfg.canny)
    w = edges.shape[1]
    margin = round(cfg.roi_margin * w)
    left, right = (round(x * birdseye.work_scale) for x in lane_columns(birdseye))
    edges[:, : max(0, left - margin)] = 0
    edges[:, min(w, right + margin):] = 0
    timings_ms["warp"] = (warped_at - started) * 1e3
    timings_ms["threshold"] = (time.perf_counter() - warped_at) * 1e3
    return edges


def lane_columns(birdseye: Birdseye) -> tuple[float, float]:
    """Canvas columns of the left and right lane line for a straight lane at the vehicle: where
    the vehicle point is, half the lane width (from the preset's scale, 3.7 m) either side."""
    half = 3.7 / 2 / birdseye.xm_per_px
    return birdseye.vehicle_point[0] - half, birdseye.vehicle_point[0] + half


def line_segments(mask: np.ndarray, cfg: HoughConfig, scale: float) -> np.ndarray:
    """HoughLinesP segments (N, 4) in canvas pixels, steeper than cfg.min_angle_deg."""
    found = cv2.HoughLinesP(mask, 1, np.pi / 180, cfg.votes, minLineLength=cfg.min_length_px,
                            maxLineGap=cfg.max_gap_px)
    if found is None:
        return np.empty((0, 4))
    segments = found.reshape(-1, 4).astype(np.float64) / scale
    dx, dy = segments[:, 2] - segments[:, 0], segments[:, 3] - segments[:, 1]
    steep = np.degrees(np.arctan2(np.abs(dy), np.abs(dx))) >= cfg.min_angle_deg
    return segments[steep]


def side_lines(segments: np.ndarray, vehicle_x: float, bottom: float, spread_px: float) -> dict[str, np.ndarray | None]:
    """One line (B, C) of x = B y + C per side: the length-weighted mean of the side's segments
    within `spread_px` (at the canvas bottom) of their weighted median."""
    out: dict[str, np.ndarray | None] = dict.fromkeys(SIDES)
    if not len(segments):
        return out
    dx, dy = segments[:, 2] - segments[:, 0], segments[:, 3] - segments[:, 1]
    slope = dx / dy
    intercept = segments[:, 0] - slope * segments[:, 1]
    at_bottom = slope * bottom + intercept
    length = np.hypot(dx, dy)
    for side, on_side in (("left", at_bottom < vehicle_x), ("right", at_bottom >= vehicle_x)):
        if not on_side.any():
            continue
        xs, weights = at_bottom[on_side], length[on_side]
        order = np.argsort(xs)
        median = xs[order][np.searchsorted(np.cumsum(weights[order]), weights.sum() / 2)]
        keep = np.abs(xs - median) < spread_px
        w = weights[keep]
        out[side] = np.array([np.average(slope[on_side][keep], weights=w),
                              np.average(intercept[on_side][keep], weights=w)])
    return out


class HoughDetector:
    """Hough lines per frame, smoothed; the `Detector` of lanetrack.pipeline."""

    def __init__(self, birdseye: Birdseye, cfg: HoughConfig, tracking: TrackingConfig) -> None:
        self.birdseye, self.cfg, self.tracking = birdseye, cfg, tracking
        self.reset()

    def reset(self) -> None:
        self._lines: dict[Side, np.ndarray | None] = dict.fromkeys(SIDES)
        self._held = dict.fromkeys(SIDES, 0)

    def search(self, mask: np.ndarray) -> SearchResult:
        b = self.birdseye
        segments = line_segments(mask, self.cfg, b.work_scale)
        found = side_lines(segments, b.vehicle_point[0], b.canvas_size[1], self.cfg.spread_px)
        fits = {side: None if line is None else LineFit(np.array([0.0, *line]), 0.0, 0.0, float(b.canvas_size[1]))
                for side, line in found.items()}
        return SearchResult("hough", fits["left"], fits["right"], EMPTY, EMPTY)

    def update(self, search: SearchResult) -> LaneEstimate:
        events = []
        measured = {}
        for side in SIDES:
            fit = search.fit(side)
            previous = self._lines[side]
            if fit is not None:
                line = fit.coeffs[1:]
                smooth = self.cfg.smoothing
                self._lines[side] = line if previous is None else smooth * previous + (1 - smooth) * line
                self._held[side] = 0
                measured[side] = True
            else:
                measured[side] = False
                if previous is not None:
                    self._held[side] += 1
                    if self._held[side] > self.cfg.hold_frames:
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
