"""Find lane-line pixels in the bird's-eye mask and fit x = D y^3 + A y^2 + B y + C per line.

Two searches: sliding windows started at the histogram peaks of the mask's lower part (from
scratch), and a look-ahead band around given fits (when the tracker predicts where the lines
are). Both return canvas-pixel fits, whatever the mask's work resolution.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from lanetrack.config import SearchConfig
from lanetrack.frame import LineFit, LinePixels, SearchResult, Window
from lanetrack.geometry.measure import polyval


def mask_pixels(mask: np.ndarray, scale: float) -> tuple[np.ndarray, np.ndarray]:
    """Nonzero pixels of a work-resolution mask as canvas coordinates, sorted by row."""
    found = cv2.findNonZero(mask)
    if found is None:
        empty = np.empty(0, np.float32)
        return empty, empty
    points = found.reshape(-1, 2).astype(np.float32)
    points += 0.5  # pixel centers, so canvas coordinates do not depend on the work scale
    points /= scale
    points -= 0.5
    return points[:, 0].copy(), points[:, 1].copy()


def fit_line(pixels: LinePixels, scale: float, config: SearchConfig) -> LineFit | None:
    """Least-squares x = D y^3 + A y^2 + B y + C (near rows weighted more, see `_Moments`), or
    None with less support than `config.min_fit_pixels` (canvas pixels) or no vertical extent."""
    trimmed = _trimmed(pixels, scale, config)
    return None if trimmed is None else trimmed.fit(config.curvature_rate_prior)


@dataclass(frozen=True)
class _Trimmed:
    """A line's solution (d, a, b, c in t) on the pixels it kept, and their moments."""

    moments: _Moments
    scaled: np.ndarray
    rms: float
    support_px: float
    y_span: float

    def fit(self, prior: float) -> LineFit:
        covariance = _covariance(self.moments.normal, prior, self.rms, self.moments.weight)
        return LineFit(self.scaled / _FIT_POWERS, self.support_px, self.rms, self.y_span, covariance)


def _trimmed(pixels: LinePixels, scale: float, config: SearchConfig) -> _Trimmed | None:
    """`fit_line`'s fit with the pixels behind it. While the pixels scatter (rms above
    `config.outlier_trigger_px`, e.g. a shadow fragment inside a window), those farther than
    `config.outlier_sigmas` rms from the curve are dropped and the curve is fitted again, up to
    TRIM_ROUNDS times: a trimmed least squares that keeps blobs from bending the line. One round
    is not enough where the line's own pixels are few against many others (a dashed line beside
    cracks and patches): the first fit lies between them and keeps both."""
    t, x = pixels.y / np.float64(_FIT_Y_UNIT), pixels.x.astype(np.float64)
    for attempt in range(TRIM_ROUNDS + 1):
        support = len(t) / scale**2
        # pixels on fewer than three rows (a tiny frame's few mask rows) fix no curve: singular
        if len(t) < 4 or support < config.min_fit_pixels or np.count_nonzero(np.diff(t)) < 2:
            return None
        y_span = float((t[-1] - t[0]) * _FIT_Y_UNIT)
        if y_span < 1.0:
            return None
        moments = _Moments.of(t, x)
        scaled = moments.solve(config.curvature_rate_prior)
        rms = moments.rms(scaled)
        if rms <= config.outlier_trigger_px or attempt == TRIM_ROUNDS:
            return _Trimmed(moments, scaled, rms, support, y_span)
        inliers = np.abs(x - polyval(scaled, t)) <= config.outlier_sigmas * rms
        if inliers.all():
            return _Trimmed(moments, scaled, rms, support, y_span)
        t, x = t[inliers], x[inliers]
    raise AssertionError("unreachable")


def fit_pair(left: LinePixels, right: LinePixels, scale: float,
             config: SearchConfig) -> tuple[LineFit | None, LineFit | None]:
    """Fit both lines. Lane lines are parallel, so when both span `min_fit_span` rows they share
    one shape (D, A, B) fitted to both lines' pixels at once, each keeping its own position C:
    the solid line steadies the dashed one, whose few dashes alone would bend a cubic (unless the
    shared shape scatters a line's pixels `parallel_tolerance_px` more than its own fit). Lines
    that do not look parallel (a camera pitched unlike its preset, a crest: straight lines that
    converge in the bird's-eye view) still share their bend (D, A), each with its own heading B
    and position C, under the same tolerance. A line spanning fewer rows (one dash, say) cannot
    fix its own shape either: it takes the other line's and fits only its position."""
    trimmed = [_trimmed(left, scale, config), _trimmed(right, scale, config)]
    spans = [part is not None and part.y_span >= config.min_fit_span for part in trimmed]
    first, second = trimmed
    if first is not None and second is not None and all(spans):
        for shared in SHARED_TIERS:
            joint = _joint_fit(first, second, config.curvature_rate_prior, shared)
            # a shape that leaves a line's pixels far from it is not the lines' one
            if all(fit.residual_px <= part.rms + config.parallel_tolerance_px
                   for fit, part in zip(joint, (first, second))):
                return joint
    fits = [None if part is None else part.fit(config.curvature_rate_prior) for part in trimmed]
    for index, pixels in enumerate((left, right)):
        fit, partner = fits[index], fits[1 - index]
        if fit is not None and not spans[index]:
            fits[index] = None
            if partner is not None and spans[1 - index]:
                fits[index] = fit_offset(pixels, partner.coeffs, fit.support_px)
    return fits[0], fits[1]


def shared_shape(left: LineFit | None, right: LineFit | None) -> int:
    """How many of (D, A, B) two fits share: 3 for `fit_pair`'s whole-shape tier (or one line
    fitted as the other shifted: the lines look parallel), 2 for its bend tier (the lines
    converge), 0 otherwise. The joint fit gives both one value for what they share."""
    if left is None or right is None:
        return 0
    for shared in SHARED_TIERS:
        if np.array_equal(left.coeffs[:shared], right.coeffs[:shared]):
            return shared
    return 0


# What two lines' joint fit shares, tried in turn: the whole shape (d, a, b), then the bend (d, a)
SHARED_TIERS = (3, 2)
COEFFICIENTS = 4  # d, a, b, c


def _joint_fit(left: _Trimmed, right: _Trimmed, prior: float, shared: int) -> tuple[LineFit, LineFit]:
    """Both lines' fits sharing the first `shared` of (d, a, b, c), each with its own rest:
    weighted least squares over both pixel sets, the normal equations assembled from each
    line's moments (the cubic term pulled toward 0 with weight `prior`, as in `_Moments.solve`)."""
    moments = (left.moments, right.moments)
    own_count = COEFFICIENTS - shared
    size = shared + 2 * own_count
    normal = np.zeros((size, size))
    rhs = np.zeros(size)
    columns = []
    for index, m in enumerate(moments):
        own = [*range(shared), *range(shared + index * own_count, shared + (index + 1) * own_count)]
        normal[np.ix_(own, own)] += m.normal
        rhs[own] += m.rhs
        columns.append(own)
    normal[0, 0] += prior
    solution = np.linalg.solve(normal, rhs)
    fits = []
    for part, m, own in zip((left, right), moments, columns):
        scaled = solution[own]
        rms = m.rms(scaled)
        covariance = _covariance(normal[np.ix_(own, own)], 0.0, rms, m.weight)
        fits.append(LineFit(scaled / _FIT_POWERS, part.support_px, rms, part.y_span, covariance,
                            part.scaled / _FIT_POWERS))
    return fits[0], fits[1]


# A line's pixels are not independent measurements (a dash, a row, a blob err together): its fit
# is taken to be as sure as this many independent points spread like its pixels would make it.
_INDEPENDENT_POINTS = 30.0


def _covariance(normal: np.ndarray, prior: float, rms: float, weight: float) -> np.ndarray:
    """Covariance of (D, A, B, C) of a weighted fit with these normal equations (in t): the
    pixels' scatter over the information of _INDEPENDENT_POINTS points spread as they are."""
    regularized = normal.copy()
    regularized[0, 0] += prior
    scaled = np.linalg.inv(regularized) * (rms * rms * weight / _INDEPENDENT_POINTS)
    return scaled / np.outer(_FIT_POWERS, _FIT_POWERS)


def fit_offset(pixels: LinePixels, shape: np.ndarray, support_px: float) -> LineFit:
    """The curve `shape` shifted sideways to fit `pixels` best (least squares in C only)."""
    y, x = pixels.y.astype(np.float64), pixels.x.astype(np.float64)
    bend = polyval(np.r_[shape[:-1], 0.0], y)
    coeffs = np.r_[shape[:-1], float(np.mean(x - bend))]
    rms = float(np.sqrt(np.mean(np.square(x - polyval(coeffs, y)))))
    return LineFit(coeffs, support_px, rms, float(y[-1] - y[0]))


# Rows are divided by this before forming the normal equations (conditioning: t about 0..1 on a
# 720-row canvas); a numerical detail that changes no result.
_FIT_Y_UNIT = 720.0
TRIM_ROUNDS = 5  # refits of a scattered line on its inliers, at most (see `_trimmed`)
_FIT_POWERS = np.array([_FIT_Y_UNIT**3, _FIT_Y_UNIT**2, _FIT_Y_UNIT, 1.0])  # (d, a, b, c) in t -> (D, A, B, C) in y


@dataclass(frozen=True)
class _Moments:
    """The weighted normal equations of a cubic x = d t^3 + a t^2 + b t + c in t = y / _FIT_Y_UNIT
    (rows scaled to about 0..1): a few dot products instead of an SVD (np.polyfit). The weights
    grow as t^2 toward the vehicle: the near rows are the sharpest, and the curvature the
    tracker reports is the one at the vehicle, which far rows on a changing curve only blur.
    The residual's sum of squares follows from the equations too (x.wx - coeffs.rhs), without
    evaluating the curve at every pixel."""

    normal: np.ndarray  # 4x4, rows and columns (d, a, b, c)
    rhs: np.ndarray
    weighted_xx: float
    weight: float

    @classmethod
    def of(cls, t: np.ndarray, x: np.ndarray) -> _Moments:
        w = t * t  # the weight, see the class docstring
        wt = w * t
        wt2 = w * w
        wt3 = wt2 * t
        s = [float(w.sum()), float(wt.sum()), float(wt2.sum()), float(wt3.sum()), float(wt2 @ w), float(wt3 @ w),
             float(wt3 @ wt)]  # sum of weight * t^k, k = 0..6
        normal = np.array([[s[6], s[5], s[4], s[3]], [s[5], s[4], s[3], s[2]],
                           [s[4], s[3], s[2], s[1]], [s[3], s[2], s[1], s[0]]])
        rhs = np.array([wt3 @ x, wt2 @ x, wt @ x, w @ x])
        return cls(normal, rhs, float((x * x) @ w), s[0])

    def solve(self, prior: float) -> np.ndarray:
        """The coefficients, the cubic term pulled toward 0 with weight `prior` (a ridge)."""
        normal = self.normal.copy()
        normal[0, 0] += prior
        return np.linalg.solve(normal, self.rhs)

    def rms(self, coeffs: np.ndarray) -> float:
        """Weighted rms residual of the pixels about `coeffs` (d, a, b, c in t)."""
        sse = self.weighted_xx - 2 * coeffs @ self.rhs + coeffs @ self.normal @ coeffs
        return math.sqrt(max(float(sse), 0.0) / self.weight)


def line_bases(mask: np.ndarray, scale: float, config: SearchConfig, lane_center_x: float,
               lane_width_px: float | None = None) -> tuple[float, float]:
    """Histogram peaks of the lower mask: starting x (canvas px) of the left and right line.

    With the lane's width known (canvas px, at the middle row of the histogram's part; the
    tracker lost its lines a moment ago), peaks that are not a lane width apart (within
    `config.margin`) are not taken as they are: a patch, a rail or a car's edge may outweigh the
    line on one side. The pair chosen then is the one a lane width apart (within a quarter of
    the margin) with the most pixels, unless it holds less than half as many as the peaks do."""
    height, width = mask.shape
    top = round(height * (1 - config.histogram_fraction))
    histogram = cv2.reduce(mask[top:], 0, cv2.REDUCE_SUM, dtype=cv2.CV_32S).ravel()
    center = int(np.clip(round((lane_center_x + 0.5) * scale - 0.5), 1, width - 1))
    edge = round(config.base_margin * scale)
    left_part = histogram[edge:center]
    right_part = histogram[center : max(center + 1, width - edge)]
    left = edge + int(np.argmax(left_part)) if left_part.size else center // 2
    right = center + int(np.argmax(right_part)) if right_part.size else (center + width) // 2
    if lane_width_px is not None and left_part.size and right_part.size:
        left, right = _paired_bases(histogram, (edge, center, center + right_part.size), (left, right),
                                    lane_width_px * scale, config.margin * scale)
    return (left + 0.5) / scale - 0.5, (right + 0.5) / scale - 0.5


def _paired_bases(histogram: np.ndarray, bounds: tuple[int, int, int], peaks: tuple[int, int],
                  span: float, tolerance: float) -> tuple[int, int]:
    """`line_bases`' pair a lane width (`span`, work px) apart, or the `peaks` when they are
    that far apart already or the pair holds less than half their pixels. `bounds` are the
    left part's first column, the centre and the right part's end."""
    left, right = peaks
    if abs(right - left - span) <= tolerance:
        return peaks
    start, center, stop = bounds
    reach = max(1, round(tolerance / 4))
    # best right column within the tolerance of a lane width beyond each column
    nearby = cv2.dilate(histogram.astype(np.float32).reshape(1, -1), np.ones((1, 2 * reach + 1), np.uint8)).ravel()
    columns = np.arange(start, center)
    partners = np.clip(np.round(columns + span).astype(np.intp), center, stop - 1)
    scores = histogram[columns] + nearby[partners]
    best = int(np.argmax(scores))
    if scores[best] < (int(histogram[left]) + int(histogram[right])) / 2:
        return peaks
    low, high = max(center, int(partners[best]) - reach), min(stop, int(partners[best]) + reach + 1)
    return int(columns[best]), low + int(np.argmax(histogram[low:high]))


def sliding_window_search(mask: np.ndarray, scale: float, config: SearchConfig, canvas_height: int,
                          lane_center_x: float, lane_width_px: float | None = None) -> SearchResult:
    """Search from scratch: windows stacked from the bottom, each recentered on its pixels
    (started a lane width apart when the lane's width is known, see `line_bases`)."""
    xs, ys = mask_pixels(mask, scale)
    bases = line_bases(mask, scale, config, lane_center_x, lane_width_px)
    window_height = canvas_height / config.n_windows
    minpix = max(1, round(config.minpix * scale * scale))
    windows: list[Window] = []
    chosen: dict[str, list[np.ndarray]] = {"left": [], "right": []}
    centers = {"left": bases[0], "right": bases[1]}
    for index in range(config.n_windows):
        y_high = canvas_height - index * window_height
        y_low = y_high - window_height
        start, stop = np.searchsorted(ys, [y_low, y_high])
        row_x = xs[start:stop]
        for side in ("left", "right"):
            x_low, x_high = centers[side] - config.margin, centers[side] + config.margin
            inside = np.flatnonzero((row_x >= x_low) & (row_x < x_high)) + start
            windows.append(Window(side, x_low, x_high, y_low, y_high, len(inside)))
            chosen[side].append(inside)
            if len(inside) >= minpix:
                centers[side] = float(np.median(xs[inside]))  # robust to scattered noise
    pixels = {side: _gather(xs, ys, chosen[side]) for side in chosen}
    return SearchResult(
        "sliding_window",
        *fit_pair(pixels["left"], pixels["right"], scale, config),
        pixels["left"], pixels["right"], tuple(windows),
    )


def look_ahead_search(mask: np.ndarray, scale: float, config: SearchConfig,
                      left: np.ndarray | None, right: np.ndarray | None) -> SearchResult:
    """Search only within `look_ahead_margin` of the given fits (None: that line is not searched)."""
    xs, ys = mask_pixels(mask, scale)
    pixels = {}
    for side, coeffs in (("left", left), ("right", right)):
        if coeffs is None:
            pixels[side] = LinePixels(xs[:0], ys[:0])
            continue
        near = np.abs(xs - polyval(coeffs, ys).astype(np.float32)) < config.look_ahead_margin
        pixels[side] = LinePixels(xs[near], ys[near])
    return SearchResult(
        "look_ahead",
        *fit_pair(pixels["left"], pixels["right"], scale, config),
        pixels["left"], pixels["right"],
        band_fits=(left, right), band_margin=float(config.look_ahead_margin),
    )


def _gather(xs: np.ndarray, ys: np.ndarray, parts: list[np.ndarray]) -> LinePixels:
    index = np.sort(np.concatenate(parts)) if parts else np.empty(0, np.intp)
    return LinePixels(xs[index], ys[index])
