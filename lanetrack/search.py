"""Find lane-line pixels in the bird's-eye mask and fit x = A y^2 + B y + C per line.

Two searches: sliding windows started at the histogram peaks of the mask's lower part (from
scratch), and a look-ahead band around given fits (when the tracker predicts where the lines
are). Both return canvas-pixel fits, whatever the mask's work resolution.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import cv2
import numpy as np

from lanetrack.config import SearchConfig
from lanetrack.measure import evaluate

Side = Literal["left", "right"]
SearchMethod = Literal["sliding_window", "look_ahead", "hough"]


@dataclass(frozen=True)
class LinePixels:
    """Canvas-pixel coordinates of the mask pixels assigned to one line (float32, sorted by y)."""

    x: np.ndarray
    y: np.ndarray

    def __len__(self) -> int:
        return len(self.x)


@dataclass(frozen=True)
class LineFit:
    """A measured second-order fit of one line and how well the pixels support it.

    `support_px` is the mask area behind the fit in canvas pixels (work pixels / scale^2), so it
    does not depend on the resolution the mask was computed at.
    """

    coeffs: np.ndarray
    support_px: float
    residual_px: float
    y_span: float


@dataclass(frozen=True)
class Window:
    """A sliding window in canvas pixels."""

    side: Side
    x_low: float
    x_high: float
    y_low: float
    y_high: float
    n_pixels: int


@dataclass(frozen=True)
class SearchResult:
    """Fits (None where too few pixels) plus what the search looked at, for drawing."""

    method: SearchMethod
    left: LineFit | None
    right: LineFit | None
    left_pixels: LinePixels
    right_pixels: LinePixels
    windows: tuple[Window, ...] = ()
    band_fits: tuple[np.ndarray | None, np.ndarray | None] = field(default=(None, None))
    band_margin: float = 0.0

    def fit(self, side: Side) -> LineFit | None:
        return self.left if side == "left" else self.right


def mask_pixels(mask: np.ndarray, scale: float) -> tuple[np.ndarray, np.ndarray]:
    """Nonzero pixels of a work-resolution mask as canvas coordinates, sorted by row."""
    points = cv2.findNonZero(mask)
    if points is None:
        empty = np.empty(0, np.float32)
        return empty, empty
    points = points.reshape(-1, 2).astype(np.float32)
    points += 0.5  # pixel centers, so canvas coordinates do not depend on the work scale
    points /= scale
    points -= 0.5
    return points[:, 0].copy(), points[:, 1].copy()


def fit_line(pixels: LinePixels, scale: float, cfg: SearchConfig) -> LineFit | None:
    """Least-squares x = A y^2 + B y + C, or None with less support than `cfg.min_fit_pixels`
    (canvas pixels) or no vertical extent.

    When the pixels scatter (rms above `cfg.outlier_trigger_px`, e.g. a shadow fragment inside a
    window), those farther than `cfg.outlier_sigmas` rms from the curve are dropped and the curve
    is fitted again once: a trimmed least squares that keeps one blob from bending the line.
    """
    t, x = pixels.y / np.float64(_FIT_Y_UNIT), pixels.x.astype(np.float64)
    for attempt in range(2):
        support = len(t) / scale**2
        if len(t) < 3 or support < cfg.min_fit_pixels:
            return None
        y_span = float((t[-1] - t[0]) * _FIT_Y_UNIT)
        if y_span < 1.0:
            return None
        scaled, rms = _least_squares_quadratic(t, x)
        if rms <= cfg.outlier_trigger_px or attempt == 1:
            return LineFit(scaled / _FIT_POWERS, support, rms, y_span)
        inliers = np.abs(x - evaluate(scaled, t)) <= cfg.outlier_sigmas * rms
        t, x = t[inliers], x[inliers]
    raise AssertionError("unreachable")


def fit_pair(left: LinePixels, right: LinePixels, scale: float,
             cfg: SearchConfig) -> tuple[LineFit | None, LineFit | None]:
    """Fit both lines; a line whose pixels span fewer than `min_fit_span` rows (one dash, say)
    cannot fix its own curvature and heading, so it takes them from the other line (lane lines
    are parallel) and fits only its position."""
    fits = [fit_line(left, scale, cfg), fit_line(right, scale, cfg)]
    for index, pixels in enumerate((left, right)):
        fit, partner = fits[index], fits[1 - index]
        if fit is not None and fit.y_span < cfg.min_fit_span:
            fits[index] = None
            if partner is not None and partner.y_span >= cfg.min_fit_span:
                fits[index] = fit_offset(pixels, partner.coeffs, fit.support_px)
    return fits[0], fits[1]


def fit_offset(pixels: LinePixels, shape: np.ndarray, support_px: float) -> LineFit:
    """The curve `shape` shifted sideways to fit `pixels` best (least squares in C only)."""
    y, x = pixels.y.astype(np.float64), pixels.x.astype(np.float64)
    bend = evaluate(np.array([shape[0], shape[1], 0.0]), y)
    coeffs = np.array([shape[0], shape[1], float(np.mean(x - bend))])
    rms = float(np.sqrt(np.mean(np.square(x - evaluate(coeffs, y)))))
    return LineFit(coeffs, support_px, rms, float(y[-1] - y[0]))


# Rows are divided by this before forming the normal equations (conditioning: t about 0..1 on a
# 720-row canvas); a numerical detail that changes no result.
_FIT_Y_UNIT = 720.0
_FIT_POWERS = np.array([_FIT_Y_UNIT**2, _FIT_Y_UNIT, 1.0])  # (a, b, c) in t = y / _FIT_Y_UNIT -> (A, B, C) in y


def _least_squares_quadratic(t: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, float]:
    """(a, b, c) minimizing sum (a t^2 + b t + c - x)^2, and the rms of that residual: the 3x3
    normal equations, which cost a few dot products instead of an SVD (np.polyfit), on rows
    scaled to about 0..1 (t = y / _FIT_Y_UNIT). The residual's sum of squares follows from them
    too (x.x - coeffs.rhs), without evaluating the curve at every pixel."""
    t2 = t * t
    n, s1, s2 = float(len(t)), t.sum(), t2.sum()
    s3, s4 = t2 @ t, t2 @ t2
    normal = np.array([[s4, s3, s2], [s3, s2, s1], [s2, s1, n]])
    rhs = np.array([t2 @ x, t @ x, x.sum()])
    coeffs = np.linalg.solve(normal, rhs)
    return coeffs, math.sqrt(max(float(x @ x - coeffs @ rhs), 0.0) / n)


def line_bases(mask: np.ndarray, scale: float, cfg: SearchConfig, lane_center_x: float) -> tuple[float, float]:
    """Histogram peaks of the lower mask: starting x (canvas px) of the left and right line."""
    height, width = mask.shape
    top = round(height * (1 - cfg.histogram_fraction))
    histogram = cv2.reduce(mask[top:], 0, cv2.REDUCE_SUM, dtype=cv2.CV_32S).ravel()
    center = int(np.clip(round((lane_center_x + 0.5) * scale - 0.5), 1, width - 1))
    edge = round(cfg.base_margin * scale)
    left_part = histogram[edge:center]
    right_part = histogram[center : max(center + 1, width - edge)]
    left = edge + int(np.argmax(left_part)) if left_part.size else center // 2
    right = center + int(np.argmax(right_part)) if right_part.size else (center + width) // 2
    return (left + 0.5) / scale - 0.5, (right + 0.5) / scale - 0.5


def sliding_window_search(mask: np.ndarray, scale: float, cfg: SearchConfig, canvas_height: int,
                          lane_center_x: float) -> SearchResult:
    """Search from scratch: windows stacked from the bottom, each recentered on its pixels."""
    xs, ys = mask_pixels(mask, scale)
    bases = line_bases(mask, scale, cfg, lane_center_x)
    window_height = canvas_height / cfg.n_windows
    minpix = max(1, round(cfg.minpix * scale * scale))
    windows: list[Window] = []
    chosen: dict[str, list[np.ndarray]] = {"left": [], "right": []}
    centers = {"left": bases[0], "right": bases[1]}
    for index in range(cfg.n_windows):
        y_high = canvas_height - index * window_height
        y_low = y_high - window_height
        start, stop = np.searchsorted(ys, [y_low, y_high])
        row_x = xs[start:stop]
        for side in ("left", "right"):
            x_low, x_high = centers[side] - cfg.margin, centers[side] + cfg.margin
            inside = np.flatnonzero((row_x >= x_low) & (row_x < x_high)) + start
            windows.append(Window(side, x_low, x_high, y_low, y_high, len(inside)))
            chosen[side].append(inside)
            if len(inside) >= minpix:
                centers[side] = float(np.median(xs[inside]))  # robust to scattered noise
    pixels = {side: _gather(xs, ys, chosen[side]) for side in chosen}
    return SearchResult(
        "sliding_window",
        *fit_pair(pixels["left"], pixels["right"], scale, cfg),
        pixels["left"], pixels["right"], tuple(windows),
    )


def look_ahead_search(mask: np.ndarray, scale: float, cfg: SearchConfig,
                      left: np.ndarray | None, right: np.ndarray | None) -> SearchResult:
    """Search only within `look_ahead_margin` of the given fits (None: that line is not searched)."""
    xs, ys = mask_pixels(mask, scale)
    pixels = {}
    for side, coeffs in (("left", left), ("right", right)):
        if coeffs is None:
            pixels[side] = LinePixels(xs[:0], ys[:0])
            continue
        near = np.abs(xs - evaluate(coeffs, ys).astype(np.float32)) < cfg.look_ahead_margin
        pixels[side] = LinePixels(xs[near], ys[near])
    return SearchResult(
        "look_ahead",
        *fit_pair(pixels["left"], pixels["right"], scale, cfg),
        pixels["left"], pixels["right"],
        band_fits=(left, right), band_margin=float(cfg.look_ahead_margin),
    )


def _gather(xs: np.ndarray, ys: np.ndarray, parts: list[np.ndarray]) -> LinePixels:
    index = np.sort(np.concatenate(parts)) if parts else np.empty(0, np.intp)
    return LinePixels(xs[index], ys[index])
