"""Tracking: a Kalman-filtered `Line` per lane boundary and the `LaneTracker` that runs the
search, checks each measurement for sanity and decides what the frame reports.

Each line's state is a cubic x = d u^3 + a u^2 + b u + c in canvas pixels about the canvas's
bottom row (u = y - that row) and the four coefficients' per-frame rates, with a
constant-velocity model. d is the change of curvature along the road (a clothoid's), so the
curvature the tracker reports at the vehicle is the road's there, extrapolated the few meters
from the nearest row seen, not the average over the look-ahead, which leads the vehicle by a
second in a curve transition. A measurement (a fresh fit) is folded in only when it passes a
Mahalanobis gate against the prediction and the lane-level checks (plausible width, parallel
lines, similar curvature); otherwise the frame uses the prediction. Measurement noise grows
when a fit rests on few pixels or fits them badly, so weak evidence moves the state less.
"""

from __future__ import annotations

import copy
from collections import deque
from dataclasses import dataclass, field

import numpy as np
from filterpy.kalman import KalmanFilter

from lanetrack.config import SearchConfig, TrackingConfig
from lanetrack.frame import LaneEstimate, LaneMeasurement, LineFit, SearchResult, Side, Source
from lanetrack.geometry.birdseye import Birdseye
from lanetrack.geometry.measure import evaluate, lane_widths_m, measure_lane, signed_curvature
from lanetrack.stages.search import look_ahead_search, sliding_window_search

COEFFS = 4
STATE_DIM = 2 * COEFFS
POSITION = COEFFS - 1  # c, the line's x at the vehicle row
SHARED = np.r_[0:POSITION, COEFFS:STATE_DIM]  # state indices of the shape (d, a, b) and every rate
# Fitted internals, not settings: the confidence features and their weights were fitted
# together (scripts/fit_confidence.py), so changing one of these values uncalibrates the confidence.
# A fit whose pixels scatter by this much (canvas px rms) has its measurement noise doubled and
# its quality (a confidence feature) halved: about twice a clean line's scatter (half its width).
_RESIDUAL_REFERENCE_PX = 8.0
# The confidence is the probability that the reported lane is right (every boundary within the
# TuSimple tolerance): logistic in `LaneTracker.confidence_features`, with the weights (bias
# first) fitted on the synthetic scenes by scripts/fit_confidence.py, which prints them and the
# reliability table on scenes of other seeds.
_CONFIDENCE_WEIGHTS = np.array([-8.371, 9.674, 3.197, -3.647, -19.078, 6.906])
# The lane's recent width: a mean over the frames with both lines measured, each moving it by
# this share of its difference (about the last 50 such frames). A line that is re-acquired on the
# wrong paint (a seam, the next lane's line, a car's edge) passes the width checks but moves the
# width away from it, while a road's width changes slowly.
_WIDTH_MEMORY_GAIN = 0.02
# The width's distance from the recent one counts from 0 at the first value (less is a road's
# own variation and the filter's noise) to 1 at the second (m).
_WIDTH_JUMP_M = (0.15, 0.5)
_STALE_FRAMES_COUNTED = 10  # frames since the staler line's measurement, counted up to this
# The weaker line's fit quality is counted up to this, about the best the scenes give: a cleaner
# fit is not more likely the right line (a clean seam is still a seam), and the logistic
# would extrapolate a weight fitted on the scenes' range.
_QUALITY_COUNTED = 0.5
# Numerical guards: a fit on almost no pixels still gets a finite noise (its inflation is capped
# here), and a new line's rates are unknown, so they start with this many times the variance of
# their process noise (10x its std), which the first frames' measurements then narrow.
_MAX_NOISE_INFLATION = 100.0
_INITIAL_RATE_VARIANCE = 100.0


def pivot_transform(pivot_y: float) -> np.ndarray:
    """T with (d, a, b, c) = T (D, A, B, C), where x = d (y - p)^3 + a (y - p)^2 + b (y - p) + c
    about row p (the fit's Taylor coefficients at p): near the vehicle they are nearly
    independent physical quantities (curvature rate, curvature, heading, lateral position), which
    is what a diagonal process noise assumes.
    """
    p = pivot_y
    return np.array([[1.0, 0.0, 0.0, 0.0], [3 * p, 1.0, 0.0, 0.0], [3 * p * p, 2 * p, 1.0, 0.0],
                     [p**3, p * p, p, 1.0]])


@dataclass
class Line:
    """One lane boundary: its Kalman filter and what it last saw.

    The filter state `kf.x` is (d, a, b, c) and their per-frame rates (constant-velocity model):
    the fit written about the canvas row `pivot_y`, the nearest the camera sees, where a fit's
    coefficients are best determined and least correlated (about the vehicle's row, beyond the
    view, they would be extrapolations with strongly correlated errors, which a diagonal
    measurement noise misstates). `coeffs` gives the filtered fit in canvas form (D, A, B, C); `last_fit` is the last accepted measurement; `history` the
    recent filtered fits (for display); `frames_since_update` counts frames without an accepted
    measurement (0 on a frame that had one). `update(None)` on a miss keeps the prediction.
    `curvature_1pm` and `base_m` give the filtered line in meters at the vehicle (`vehicle`,
    canvas px; `scale_m`, meters per canvas px in x and y).
    """

    side: Side
    cfg: TrackingConfig
    vehicle: tuple[float, float]
    scale_m: tuple[float, float]
    pivot_y: float
    kf: KalmanFilter | None = None
    last_fit: LineFit | None = None
    frames_since_update: int = 0
    history: deque = field(init=False, repr=False)
    bias: np.ndarray = field(init=False, repr=False)  # smoothed normalized innovation of (d, a, b, c)

    def __post_init__(self) -> None:
        self.history = deque(maxlen=self.cfg.history)
        self.bias = np.zeros(COEFFS)
        self._to_pivot = pivot_transform(self.pivot_y)
        self._from_pivot = np.linalg.inv(self._to_pivot)
        self._base_noise = np.diag(np.square(self.cfg.measurement_noise))
        self._base_process = np.diag(np.square([*self.cfg.process_noise, *self.cfg.rate_noise]))

    @property
    def curvature_1pm(self) -> float | None:
        """Signed curvature of the filtered line at the vehicle (positive bends right)."""
        coeffs = self.coeffs
        return None if coeffs is None else signed_curvature(coeffs, self.vehicle[1], *self.scale_m)

    @property
    def base_m(self) -> float | None:
        """Lateral position of the filtered line relative to the vehicle (left negative)."""
        coeffs = self.coeffs
        return None if coeffs is None else float((evaluate(coeffs, self.vehicle[1]) - self.vehicle[0]) * self.scale_m[0])

    @property
    def initialized(self) -> bool:
        return self.kf is not None

    @property
    def tracked(self) -> bool:
        """Initialized and measured within `max_lost_frames`: its prediction can be searched around
        and gate measurements (otherwise the line counts as lost)."""
        return self.kf is not None and self.frames_since_update < self.cfg.max_lost_frames

    @property
    def coeffs(self) -> np.ndarray | None:
        return None if self.kf is None else self._from_pivot @ self.kf.x[:COEFFS, 0]

    def measurement_noise(self, fit: LineFit) -> np.ndarray:
        """R (pivot form) for a fit: the configured noise of a well-supported fit, inflated when
        the fit rests on less mask area or its pixels scatter around the curve."""
        support = max(1.0, self.cfg.well_supported_pixels / max(fit.support_px, 1.0))
        scatter = 1.0 + (fit.residual_px / _RESIDUAL_REFERENCE_PX) ** 2
        noise = self._base_noise * min(max(support * scatter, 1.0), _MAX_NOISE_INFLATION)
        if fit.covariance is not None:  # what the pixels' spread leaves unsure, correlations kept
            noise = noise + self._to_pivot @ fit.covariance @ self._to_pivot.T
        return noise

    def _fold_in(self, coeffs: np.ndarray, r: np.ndarray) -> None:
        z = self._to_pivot @ coeffs
        if self.kf is None:
            kf = KalmanFilter(dim_x=STATE_DIM, dim_z=COEFFS)
            eye, zeros = np.eye(COEFFS), np.zeros((COEFFS, COEFFS))
            kf.F = np.block([[eye, eye], [zeros, eye * self.cfg.rate_damping]])
            kf.H = np.hstack([eye, zeros])
            kf.Q = self._base_process.copy()
            kf.x = np.r_[z, np.zeros(COEFFS)].reshape(-1, 1)
            kf.P = np.block([[r, zeros],
                             [zeros, np.diag(np.square(self.cfg.rate_noise) * _INITIAL_RATE_VARIANCE)]])
            self.kf = kf
        else:
            innovation = z - self.kf.x[:COEFFS, 0]
            spread = np.sqrt(np.diag(self.kf.P)[:COEFFS] + np.diag(r))
            self.bias += self.cfg.innovation_smoothing * (innovation / spread - self.bias)
            self.kf.update(z, R=r)

    def predict(self) -> None:
        if self.kf is not None:
            # a filter that lags (in a clothoid, a lane change) sees innovations of one sign, white
            # noise does not: a coefficient whose smoothed innovation is beyond manoeuvre_level
            # standard deviations gets its process noise scaled by the square, so it catches up
            inflation = np.clip(np.square(self.bias / self.cfg.manoeuvre_level), 1.0, self.cfg.max_process_inflation)
            self.kf.Q = self._base_process * np.tile(inflation, 2)[:, None]
            self.kf.predict()

    def gate_distance(self, fit: LineFit) -> float:
        """Squared Mahalanobis distance of a fit from the prediction."""
        innovation = self._to_pivot @ fit.coeffs - self.kf.x[:COEFFS, 0]
        covariance = self.kf.P[:COEFFS, :COEFFS] + self.measurement_noise(fit)
        return float(innovation @ np.linalg.solve(covariance, innovation))

    def accept(self, fit: LineFit) -> None:
        self._fold_in(fit.coeffs, self.measurement_noise(fit))
        self.last_fit = fit
        self.frames_since_update = 0

    def hold(self, coeffs: np.ndarray, noise: np.ndarray) -> None:
        """Pseudo-measurement (pivot-form noise) for a lost line, e.g. the other line shifted by
        the lane width, with the noise of the measurement it was derived from (inflated)."""
        self._fold_in(coeffs, noise * self.cfg.hold_noise_inflation)
        self.frames_since_update += 1

    def miss(self) -> None:
        if self.kf is not None:
            self.kf.update(None)
        self.frames_since_update += 1

    def adopt(self, other: Line, shift_px: float = 0.0) -> None:
        """Take over `other`'s filter shifted sideways by `shift_px`: on a lane change the crossed
        line becomes the other side of the new lane (no shift) and the new lane's far line starts
        one lane width beyond it (shifted, with its position less certain until it is measured)."""
        kf = copy.deepcopy(other.kf)
        if shift_px:
            kf.x[POSITION, 0] += shift_px
            kf.P[POSITION, POSITION] += self.cfg.lane_change_position_std_px**2
        self.kf, self.last_fit, self.frames_since_update = kf, other.last_fit, other.frames_since_update
        self.bias = other.bias.copy()
        self.history.clear()

    @property
    def position_rate_px(self) -> float:
        """How fast the line moves sideways at the vehicle row, canvas px per frame (the filter's
        rates carried to that row): the vehicle's lateral motion relative to the lane, negated."""
        return float(evaluate(self._from_pivot @ self.kf.x[COEFFS:, 0], self.vehicle[1]))

    def remember(self) -> None:
        if self.kf is not None:
            self.history.append(self.coeffs)

    def reset(self) -> None:
        self.kf, self.last_fit, self.frames_since_update = None, None, 0
        self.bias = np.zeros(COEFFS)
        self.history.clear()


def check_pair(left: np.ndarray, right: np.ndarray, birdseye: Birdseye, cfg: TrackingConfig) -> str | None:
    """Lane-level sanity of two fits; the name of the failed check, or None when plausible."""
    widths = lane_widths_m(left, right, birdseye.canvas_size[1], birdseye.xm_per_px)
    low, high = cfg.lane_width_m
    if widths[-1] < low or widths[-1] > high:
        return f"lane width {widths[-1]:.2f} m outside {low}-{high} m"
    if widths.min() < low * 0.75 or widths.max() > high * 1.25:
        return f"lane width {widths.min():.2f}-{widths.max():.2f} m along the lane"
    if widths.max() - widths.min() > cfg.max_width_change_m:
        return f"lines not parallel (width changes {widths.max() - widths.min():.2f} m)"
    y = birdseye.vehicle_point[1]
    kl = signed_curvature(left, y, birdseye.xm_per_px, birdseye.ym_per_px)
    kr = signed_curvature(right, y, birdseye.xm_per_px, birdseye.ym_per_px)
    straight = 1.0 / cfg.straight_radius_m
    if abs(kl) > straight and abs(kr) > straight:
        ratio = max(abs(kl), abs(kr)) / min(abs(kl), abs(kr))
        if ratio > cfg.curvature_ratio or np.sign(kl) != np.sign(kr):
            return f"curvatures differ (radius {1 / abs(kl):.0f} m vs {1 / abs(kr):.0f} m)"
    return None


class LaneTracker:
    """Per-video tracking state: `search(mask)` then `update(result)` for each frame."""

    def __init__(self, birdseye: Birdseye, search: SearchConfig, tracking: TrackingConfig, fps: float) -> None:
        """`fps`, the video's frame rate, turns per-frame lateral motion into time to crossing."""
        self.birdseye, self.search_cfg, self.cfg, self.fps = birdseye, search, tracking, fps
        scale_m = (birdseye.xm_per_px, birdseye.ym_per_px)
        pivot_y = float(birdseye.canvas_size[1])  # the nearest row the camera sees, see `Line`
        self.lines = {side: Line(side, tracking, birdseye.vehicle_point, scale_m, pivot_y) for side in ("left", "right")}
        self.lane_width_px: float | None = None
        self.recent_width_px: float | None = None  # see _WIDTH_MEMORY_GAIN
        self.lane_index = 0  # kept through a search restart: a lost lane is not a lane change
        self.departure: Side | None = None

    def reset(self) -> None:
        for line in self.lines.values():
            line.reset()
        self.lane_width_px = self.recent_width_px = None
        self.departure = None

    def _search(self, mask: np.ndarray) -> SearchResult:
        b = self.birdseye
        left, right = self.lines["left"], self.lines["right"]
        if self.cfg.enabled and left.tracked and right.tracked:
            return look_ahead_search(mask, b.work_scale, self.search_cfg, left.coeffs, right.coeffs)
        center_x = b.vehicle_point[0]
        if left.coeffs is not None and right.coeffs is not None:
            center_x = float(evaluate((left.coeffs + right.coeffs) / 2, b.canvas_size[1]))
        return sliding_window_search(mask, b.work_scale, self.search_cfg, b.canvas_size[1], center_x)

    def search(self, mask: np.ndarray) -> SearchResult:
        """Predict both lines to this frame, then search the mask (look-ahead when tracked)."""
        for line in self.lines.values():
            line.predict()
        return self._search(mask)

    def update(self, result: SearchResult) -> LaneEstimate:
        """Fold this frame's sane measurements in and report the lane."""
        if not self.cfg.enabled:
            return self._raw_estimate(result)
        events: list[str] = []
        accepted = self._validate(result, events)
        for side, line in self.lines.items():
            fit = result.fit(side)
            was_lost = line.initialized and not line.tracked
            if accepted[side]:
                line.accept(fit)
                if was_lost:
                    events.append(f"{side} line recovered")
        self._hold_or_miss(accepted, events)
        self._share_lateral_rate(accepted)
        self._follow_lane_change(events)
        return self._estimate(result, accepted, events)

    def _share_lateral_rate(self, accepted: dict[str, bool]) -> None:
        """Both lines move sideways at the vehicle's lateral speed and have one shape (the lane
        keeps its width): with both measured, each filter's rate of c and its shape (d, a, b)
        and their rates are replaced by their precision-weighted means, so one line's
        measurement noise does not make the width jitter."""
        if not (accepted["left"] and accepted["right"]):
            return
        filters = [self.lines[side].kf for side in ("left", "right")]
        weights = [1.0 / np.diagonal(kf.P)[SHARED] for kf in filters]
        value = sum(w * kf.x[SHARED, 0] for w, kf in zip(weights, filters)) / sum(weights)
        for kf in filters:
            kf.x[SHARED, 0] = value

    def _follow_lane_change(self, events: list[str]) -> None:
        """When the vehicle's center has crossed a tracked line, that line becomes the other side
        of the new lane and the new lane's far line is started a lane width beyond it, so
        tracking goes on without a lost period."""
        left, right = self.lines["left"], self.lines["right"]
        if left.coeffs is None or right.coeffs is None or self.lane_width_px is None:
            return
        if right.tracked and right.base_m < 0:  # the vehicle is right of the right line
            left.adopt(right)
            right.adopt(left, self.lane_width_px)
            self.lane_index += 1
            events.append("lane change right")
        elif left.tracked and left.base_m > 0:
            right.adopt(left)
            left.adopt(right, -self.lane_width_px)
            self.lane_index -= 1
            events.append("lane change left")

    def _departure(self, left: Line, right: Line, events: list[str]) -> float | None:
        """Update `self.departure` (the side a wheel is over, or will reach within
        `departure_time_s` at the present lateral speed); an event when a warning starts.
        Returns the time until a wheel reaches the line the vehicle moves toward (0 when over it;
        None when not moving toward either)."""
        half_width = self.cfg.vehicle_width_m / 2
        gaps = {"left": -left.base_m - half_width, "right": right.base_m - half_width}  # m, < 0: over
        # lines moving left in the canvas (negative rate) mean the vehicle moves right
        speed_mps = -(left.position_rate_px + right.position_rate_px) / 2 * self.birdseye.xm_per_px * self.fps
        toward: Side = "right" if speed_mps > 0 else "left"
        time_s = max(gaps[toward], 0.0) / abs(speed_mps) if speed_mps else None
        over = [side for side, gap in gaps.items() if gap <= 0]
        if over:
            departure: Side | None = over[0]
        elif time_s is not None and time_s < self.cfg.departure_time_s:
            departure = toward
        else:
            departure = None
        if departure is not None and departure != self.departure:
            reason = "wheel over the line" if gaps[departure] <= 0 else f"line in {time_s:.1f} s"
            events.append(f"departure warning {departure}: {reason}")
        self.departure = departure
        return 0.0 if over else time_s

    def _validate(self, result: SearchResult, events: list[str]) -> dict[str, bool]:
        """Which measured fits may be folded in; rejected ones are named in `events`."""
        gated: dict[str, bool] = {}
        for side, line in self.lines.items():
            fit = result.fit(side)
            if fit is None:
                gated[side] = False
            elif fit.residual_px > self.cfg.max_residual_px:
                gated[side] = False
                events.append(f"{side} measurement rejected: scattered pixels (residual {fit.residual_px:.0f} px)")
            elif line.tracked:
                distance = line.gate_distance(fit)
                gated[side] = distance <= self.cfg.gate_chi2
                if not gated[side]:
                    events.append(f"{side} measurement rejected: far from prediction (d2={distance:.0f})")
            else:
                gated[side] = True
        left_fit, right_fit = result.left, result.right
        if gated["left"] and gated["right"]:
            problem = check_pair(left_fit.own_coeffs, right_fit.own_coeffs, self.birdseye, self.cfg)
            if problem is None:
                return gated
            events.append(f"measurement rejected: {problem}")
            return {"left": False, "right": False}
        for side, other in (("left", "right"), ("right", "left")):
            partner = self.lines[other].coeffs
            if gated[side] and partner is not None and self.lines[other].frames_since_update <= self.cfg.hold_frames:
                own = result.fit(side).own_coeffs
                pair = (own, partner) if side == "left" else (partner, own)
                problem = check_pair(*pair, self.birdseye, self.cfg)
                if problem is not None:
                    events.append(f"{side} measurement rejected: {problem}")
                    gated[side] = False
            elif gated[side] and not self.lines[side].initialized:
                gated[side] = False  # a lone line cannot start a lane: wait for both
        return gated

    def _hold_or_miss(self, accepted: dict[str, bool], events: list[str]) -> None:
        if accepted["left"] and accepted["right"]:  # the width at the vehicle, where it is measured
            row = self.birdseye.vehicle_point[1]
            self.lane_width_px = float(evaluate(self.lines["right"].coeffs, row) - evaluate(self.lines["left"].coeffs, row))
            recent = self.lane_width_px if self.recent_width_px is None else self.recent_width_px
            self.recent_width_px = recent + _WIDTH_MEMORY_GAIN * (self.lane_width_px - recent)
        for side, other in (("left", "right"), ("right", "left")):
            line = self.lines[side]
            if accepted[side]:
                continue
            if (accepted[other] and self.lane_width_px is not None
                    and line.frames_since_update < self.cfg.hold_frames):
                shift = -self.lane_width_px if side == "left" else self.lane_width_px
                partner = self.lines[other]
                line.hold(partner.coeffs + np.r_[np.zeros(POSITION), shift],
                          partner.measurement_noise(partner.last_fit))
            else:
                line.miss()
            if line.frames_since_update == self.cfg.max_lost_frames:
                events.append(f"{side} line lost")
        if all(ln.frames_since_update > max(self.cfg.hold_frames, self.cfg.max_lost_frames)
               for ln in self.lines.values()):
            if any(ln.initialized for ln in self.lines.values()):
                events.append("lane lost: search restarted")
            self.reset()

    def _estimate(self, result: SearchResult, accepted: dict[str, bool], events: list[str]) -> LaneEstimate:
        left, right = self.lines["left"], self.lines["right"]
        for line in (left, right):
            line.remember()
        if left.coeffs is None or right.coeffs is None:
            self.departure = None
            return LaneEstimate("none", None, None, None, 0.0, (False, False), tuple(events),
                                lane_index=self.lane_index)
        source: Source = result.method if (accepted["left"] or accepted["right"]) else "predicted"
        time_to_crossing_s = self._departure(left, right, events)
        measurement = self._measure(left.coeffs, right.coeffs)
        z = _CONFIDENCE_WEIGHTS[0] + _CONFIDENCE_WEIGHTS[1:] @ self.confidence_features(accepted)
        confidence = float(1.0 / (1.0 + np.exp(-z)))
        return LaneEstimate(source, left.coeffs, right.coeffs, measurement, confidence,
                            (accepted["left"], accepted["right"]), tuple(events),
                            (tuple(left.history), tuple(right.history)),
                            self.lane_index, self.departure, time_to_crossing_s)

    def confidence_features(self, accepted: dict[str, bool]) -> np.ndarray:
        """What the confidence is computed from, each about 0..1: the weaker line's last fit
        (support and scatter), the share of lines measured this frame, how long ago the staler
        line was measured, how far the lane's width at the vehicle is from its recent width, and
        the weaker line's support alone (a line seen only at the canvas's edge, as when the
        preset does not fit the camera)."""
        left, right = self.lines["left"], self.lines["right"]
        stale = max(left.frames_since_update, right.frames_since_update)
        jump = 0.0
        if self.recent_width_px is not None:
            row = self.birdseye.vehicle_point[1]
            width_px = float(evaluate(right.coeffs, row) - evaluate(left.coeffs, row))
            low, high = _WIDTH_JUMP_M
            jump = float(np.clip((abs(width_px - self.recent_width_px) * self.birdseye.xm_per_px - low) / (high - low),
                                 0.0, 1.0))
        return np.array([
            min(self._fit_quality(left), self._fit_quality(right), _QUALITY_COUNTED) / _QUALITY_COUNTED,
            (accepted["left"] + accepted["right"]) / 2,
            min(stale, _STALE_FRAMES_COUNTED) / _STALE_FRAMES_COUNTED,
            jump,
            min(self._support(left), self._support(right)),
        ])

    def _support(self, line: Line) -> float:
        """0..1: the square root of the last accepted fit's share of a well-supported fit."""
        fit = line.last_fit
        return 0.0 if fit is None else float(np.sqrt(min(1.0, fit.support_px / self.cfg.well_supported_pixels)))

    def _fit_quality(self, line: Line) -> float:
        """0..1: the last accepted fit's support (`_support`) over its scatter."""
        fit = line.last_fit
        if fit is None:
            return 0.0
        return self._support(line) / (1.0 + (fit.residual_px / _RESIDUAL_REFERENCE_PX) ** 2)

    def _raw_estimate(self, result: SearchResult) -> LaneEstimate:
        """The per-frame detector's answer: fits as measured, no sanity checks."""
        if result.left is None or result.right is None:
            return LaneEstimate("none", None, None, None, 0.0, (False, False))
        measurement = self._measure(result.left.coeffs, result.right.coeffs)
        support = min(result.left.support_px, result.right.support_px) / self.cfg.well_supported_pixels
        return LaneEstimate(result.method, result.left.coeffs, result.right.coeffs, measurement,
                            float(min(1.0, support)), (True, True))

    def _measure(self, left: np.ndarray, right: np.ndarray) -> LaneMeasurement:
        b = self.birdseye
        return measure_lane(left, right, b.vehicle_point, b.canvas_size[1], b.xm_per_px, b.ym_per_px)
