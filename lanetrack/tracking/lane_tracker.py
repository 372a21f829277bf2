"""The lane tracker: `LaneTracker` runs the search, checks each measurement for sanity, folds
the sane ones into the two `Line` filters and decides what the frame reports, with its confidence.

A measurement (a fresh fit) is folded in only when it passes a Mahalanobis gate against the
prediction and the lane-level checks of `check_pair` (plausible width, parallel lines, similar
curvature); otherwise the frame uses the prediction.
"""

from __future__ import annotations

import numpy as np

from lanetrack.config import SearchConfig, TrackingConfig
from lanetrack.frame import LaneEstimate, LaneMeasurement, LinePixels, SearchResult, Side, Source
from lanetrack.geometry.birdseye import Birdseye
from lanetrack.geometry.measure import WIDTH_SAMPLE_ROWS, measure_lane, polyval, signed_curvature
from lanetrack.stages.search import look_ahead_search, shared_shape, sliding_window_search
from lanetrack.tracking.line import HEADING, RESIDUAL_REFERENCE_PX, SHARED, SHARED_BEND, Line

# Fitted internals, not settings: the confidence features and their weights were fitted
# together (tests/fit_confidence.py) with the line's RESIDUAL_REFERENCE_PX, so changing one of
# these values uncalibrates the confidence.
# The confidence is the probability that the reported lane is right (every boundary within the
# TuSimple tolerance): logistic in `LaneTracker.confidence_features`, with the weights (bias
# first) fitted on the synthetic scenes by tests/fit_confidence.py, which prints them and the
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
# Lines that converge (a camera pitched unlike its preset) are a looser model than parallel ones,
# which two wrong fits fit too: such a lane's confidence is scaled by the share of this many
# frames it has been measured converging on (a preset's misfit persists, a chance pair does not).
_CONVERGING_CONFIRM_FRAMES = 5
SIDES: tuple[Side, Side] = ("left", "right")
PARTNERS: tuple[tuple[Side, Side], ...] = (("left", "right"), ("right", "left"))  # each side and the other


def check_pair(left: np.ndarray, right: np.ndarray, birdseye: Birdseye, config: TrackingConfig,
               seen_from_row: float = 0.0, converging: bool = False) -> str | None:
    """Lane-level sanity of two fits; the name of the failed check, or None when plausible.

    The width along the lane is judged on the canvas rows from `seen_from_row` down, where the
    lines were seen (above them a fit is an extrapolation). Lines whose fits share one bend but
    not one heading (`converging`) are judged as a straight trend and what departs from it: a
    camera pitched unlike its preset, a crest or a dip make parallel lines converge or diverge,
    and since a homography keeps straight lines straight, the width then changes linearly (by at
    most `max_convergence` of itself over the canvas height); fits that bend apart depart from
    the trend (by at most `max_width_change_m`, the spread allowed to other lines' width)."""
    height = birdseye.canvas_size[1]
    rows = np.linspace(min(max(seen_from_row, 0.0), height - 1.0), height, WIDTH_SAMPLE_ROWS)
    widths = polyval(np.subtract(right, left), rows) * birdseye.xm_per_px
    low, high = config.lane_width_m
    if widths[-1] < low or widths[-1] > high:
        return f"lane width {widths[-1]:.2f} m outside {low}-{high} m"
    departure = widths
    if converging:
        centred = rows - rows.mean()
        slope = float(centred @ (widths - widths.mean()) / (centred @ centred))  # m per row, least squares
        if abs(slope) * height / widths[-1] > config.max_convergence:
            return f"lines converge (width {widths.min():.2f}-{widths.max():.2f} m along the lane)"
        departure = widths - slope * centred
    elif widths.min() < low * 0.75 or widths.max() > high * 1.25:
        return f"lane width {widths.min():.2f}-{widths.max():.2f} m along the lane"
    if departure.max() - departure.min() > config.max_width_change_m:
        return f"lines not parallel (width changes {departure.max() - departure.min():.2f} m)"
    y = birdseye.vehicle_point[1]
    kl = signed_curvature(left, y, birdseye.xm_per_px, birdseye.ym_per_px)
    kr = signed_curvature(right, y, birdseye.xm_per_px, birdseye.ym_per_px)
    straight = 1.0 / config.straight_radius_m
    if abs(kl) > straight and abs(kr) > straight:
        ratio = max(abs(kl), abs(kr)) / min(abs(kl), abs(kr))
        if ratio > config.curvature_ratio or np.sign(kl) != np.sign(kr):
            return f"curvatures differ (radius {1 / abs(kl):.0f} m vs {1 / abs(kr):.0f} m)"
    return None


def _slope(coeffs: np.ndarray, y: float) -> float:
    """dx/dy of a canvas-form cubic (D, A, B, C) at row y."""
    d, a, b, _ = coeffs
    return float(3 * d * y * y + 2 * a * y + b)


def _top_row(pixels: LinePixels) -> float:
    """The farthest canvas row a line's pixels reach (they are sorted by row); 0 with none."""
    return float(pixels.y[0]) if len(pixels) else 0.0


class LaneTracker:
    """Per-video tracking state: `search(mask)` then `update(result)` for each frame."""

    def __init__(self, birdseye: Birdseye, search: SearchConfig, tracking: TrackingConfig, fps: float) -> None:
        """`fps`, the video's frame rate, turns per-frame lateral motion into time to crossing."""
        self.birdseye, self.search_config, self.config, self.fps = birdseye, search, tracking, fps
        scale_m = (birdseye.xm_per_px, birdseye.ym_per_px)
        pivot_y = float(birdseye.canvas_size[1])  # the nearest row the camera sees, see `Line`
        self.lines = {side: Line(side, tracking, birdseye.vehicle_point, scale_m, pivot_y) for side in SIDES}
        self.lane_width_px: float | None = None
        self.heading_gap = 0.0  # d(width)/dy at the vehicle, canvas px per row (0: parallel lines)
        self.converging_frames = 0  # frames measured converging since the lane last was parallel
        self.recent_width_px: float | None = None  # see _WIDTH_MEMORY_GAIN
        self.trusted_width_px: float | None = None  # the recent width when both lines were last measured confidently
        self.lane_index = 0  # kept through a search restart: a lost lane is not a lane change
        self.last_change: Side | None = None  # the direction of a lane change while the vehicle is near its line
        self.departure: Side | None = None
        self.held_back: Side | None = None  # a departure not warned of: the lane was uncertain

    def reset(self) -> None:
        for line in self.lines.values():
            line.reset()
        self.lane_width_px = self.recent_width_px = self.trusted_width_px = None
        self.heading_gap = 0.0
        self.converging_frames = 0
        self.departure = self.held_back = self.last_change = None

    def _search(self, mask: np.ndarray) -> SearchResult:
        b = self.birdseye
        left, right = self.lines["left"], self.lines["right"]
        if self.config.enabled and left.tracked and right.tracked:
            return look_ahead_search(mask, b.work_scale, self.search_config, left.coeffs, right.coeffs)
        center_x = b.vehicle_point[0]
        if left.coeffs is not None and right.coeffs is not None:
            center_x = float(polyval((left.coeffs + right.coeffs) / 2, b.canvas_size[1]))
        width_px = self.trusted_width_px
        if width_px is not None:  # at the histogram part's middle row: converging lines' width changes
            band_row = b.canvas_size[1] * (1 - self.search_config.histogram_fraction / 2)
            width_px -= self.heading_gap * (b.vehicle_point[1] - band_row)
        return sliding_window_search(mask, b.work_scale, self.search_config, b.canvas_size[1], center_x, width_px)

    def search(self, mask: np.ndarray) -> SearchResult:
        """Predict both lines to this frame, then search the mask (look-ahead when tracked)."""
        for line in self.lines.values():
            line.predict()
        return self._search(mask)

    def update(self, result: SearchResult) -> LaneEstimate:
        """Fold this frame's sane measurements in and report the lane."""
        if not self.config.enabled:
            return self._raw_estimate(result)
        events: list[str] = []
        accepted = self._validate(result, events)
        for side, line in self.lines.items():
            fit = result.fit(side)
            was_lost = line.initialized and not line.tracked
            if accepted[side]:
                assert fit is not None  # only a measured fit is accepted
                line.accept(fit)
                if was_lost:
                    events.append(f"{side} line recovered")
        parallel = shared_shape(result.left, result.right) != HEADING
        self._hold_or_miss(accepted, events, parallel)
        self._share_lateral_rate(accepted, parallel)
        self._follow_lane_change(events)
        return self._estimate(result, accepted, events)

    def _share_lateral_rate(self, accepted: dict[str, bool], parallel: bool) -> None:
        """Both lines move sideways at the vehicle's lateral speed and have one shape (the lane
        keeps its width): with both measured, each filter's rate of c and its shape (d, a, b)
        and their rates are replaced by their precision-weighted means, so one line's
        measurement noise does not make the width jitter. Lines whose fits shared only the bend
        (`parallel` false: they converge, under a preset that does not fit the camera) share only
        the bend (d, a) and the rates: each keeps its own heading."""
        if not (accepted["left"] and accepted["right"]):
            return
        shared = SHARED if parallel else SHARED_BEND
        filters = [self.lines[side].filter for side in SIDES]
        weights = [1.0 / np.diagonal(kf.P)[shared] for kf in filters]
        value = sum(w * kf.x[shared, 0] for w, kf in zip(weights, filters)) / sum(weights)
        for kf in filters:
            kf.x[shared, 0] = value

    def _follow_lane_change(self, events: list[str]) -> None:
        """When the vehicle's center has crossed a tracked line, that line becomes the other side
        of the new lane and the new lane's far line is started a lane width beyond it, so
        tracking goes on without a lost period."""
        left, right = self.lines["left"], self.lines["right"]
        left_m, right_m = left.base_m, right.base_m  # None until the line has a filter
        if left_m is None or right_m is None or self.lane_width_px is None:
            return
        # a change back is reported only once the line just crossed is clearly back on its side
        margin_m = self.config.lane_change_hysteresis_m
        right_past = right_m < (-margin_m if self.last_change == "left" else 0.0)
        left_past = left_m > (margin_m if self.last_change == "right" else 0.0)
        if abs(left_m + right_m) < abs(left_m - right_m) - 2 * margin_m:  # well inside a lane again
            self.last_change = None
        if right.tracked and right_past:  # the vehicle is right of the right line
            self.last_change = "right"
            left.adopt(right)
            right.adopt(left, self.lane_width_px)
            self.lane_index += 1
            events.append("lane change right")
        elif left.tracked and left_past:
            self.last_change = "left"
            right.adopt(left)
            left.adopt(right, -self.lane_width_px)
            self.lane_index -= 1
            events.append("lane change left")

    def _departure(self, left: Line, right: Line, events: list[str], confidence: float) -> float | None:
        """Update `self.departure` (the side a wheel is over, or will reach within
        `departure_time_s` at the present lateral speed); an event when a warning starts, or
        when one is held back because the lane is less sure than `min_confidence` (a wrong lane
        must not warn). Returns the time until a wheel reaches the line the vehicle moves toward
        (0 when over it; None when not moving toward either)."""
        half_width = self.config.vehicle_width_m / 2
        left_m, right_m = left.base_m, right.base_m
        assert left_m is not None and right_m is not None  # both lines have filters
        gaps: dict[Side, float] = {"left": -left_m - half_width, "right": right_m - half_width}  # m, <0: over
        # lines moving left in the canvas (negative rate) mean the vehicle moves right
        speed_mps = -(left.position_rate_px + right.position_rate_px) / 2 * self.birdseye.xm_per_px * self.fps
        toward: Side = "right" if speed_mps > 0 else "left"
        time_s = max(gaps[toward], 0.0) / abs(speed_mps) if speed_mps else None
        over = [side for side, gap in gaps.items() if gap <= 0]
        if over:
            departure: Side | None = over[0]
        elif time_s is not None and time_s < self.config.departure_time_s:
            departure = toward
        else:
            departure = None
        if departure is not None and confidence < self.config.min_confidence:
            if departure != self.held_back:
                events.append(f"departure {departure} held back: confidence {confidence:.2f} below"
                              f" {self.config.min_confidence:g}")
            self.held_back, departure = departure, None
        elif departure is None:
            self.held_back = None
        if departure is not None and departure != self.departure:
            reason = "wheel over the line" if gaps[departure] <= 0 else f"line in {time_s:.1f} s"
            events.append(f"departure warning {departure}: {reason}")
        self.departure = departure
        return 0.0 if over else time_s

    def _check_fits(self, result: SearchResult) -> str | None:
        """`check_pair` on a frame's two fits (each line's own); when their joint fit shared only
        the bend, as converging lines over the rows both were seen on (parallel ones, and lines
        that share nothing, over the whole canvas: there a fit that bends off where it was not
        seen gives away a fit on scattered blobs)."""
        assert result.left is not None and result.right is not None  # only measured fits pass the gate
        if shared_shape(result.left, result.right) != HEADING:
            return check_pair(result.left.own_coeffs, result.right.own_coeffs, self.birdseye, self.config)
        seen_from = max(_top_row(result.left_pixels), _top_row(result.right_pixels))
        return check_pair(result.left.own_coeffs, result.right.own_coeffs, self.birdseye, self.config, seen_from,
                          converging=True)

    def _validate(self, result: SearchResult, events: list[str]) -> dict[str, bool]:
        """Which measured fits may be folded in; rejected ones are named in `events`."""
        gated: dict[str, bool] = {}
        for side, line in self.lines.items():
            fit = result.fit(side)
            if fit is None:
                gated[side] = False
            elif fit.residual_px > self.config.max_residual_px:
                gated[side] = False
                events.append(f"{side} measurement rejected: scattered pixels (residual {fit.residual_px:.0f} px)")
            elif line.tracked:
                distance = line.gate_distance(fit)
                gated[side] = distance <= self.config.gate_chi2
                if not gated[side]:
                    events.append(f"{side} measurement rejected: far from prediction (d2={distance:.0f})")
            else:
                gated[side] = True
        if gated["left"] and gated["right"]:
            problem = self._check_fits(result)
            if problem is None:
                return gated
            events.append(f"measurement rejected: {problem}")
            return {"left": False, "right": False}
        for side, other in PARTNERS:
            partner = self.lines[other].coeffs
            if gated[side] and partner is not None and self.lines[other].frames_since_update <= self.config.hold_frames:
                fit = result.fit(side)
                assert fit is not None  # only a measured fit passes the gate
                own = fit.own_coeffs
                pair_left, pair_right = (own, partner) if side == "left" else (partner, own)
                converging = self.heading_gap != 0.0  # the lane was last measured converging
                seen_from = _top_row(result.left_pixels if side == "left" else result.right_pixels) if converging else 0.0
                problem = check_pair(pair_left, pair_right, self.birdseye, self.config, seen_from, converging)
                if problem is not None:
                    events.append(f"{side} measurement rejected: {problem}")
                    gated[side] = False
            elif gated[side] and not self.lines[side].initialized:
                gated[side] = False  # a lone line cannot start a lane: wait for both
        return gated

    def _hold_or_miss(self, accepted: dict[str, bool], events: list[str], parallel: bool) -> None:
        """Hold a line that was not measured off the other (shifted by the lane's width at the
        vehicle and, for lines that converge, turned by their heading gap, both as last measured
        together), or let it miss."""
        row = self.birdseye.vehicle_point[1]
        if accepted["left"] and accepted["right"]:  # the width at the vehicle, where it is measured
            left_coeffs, right_coeffs = self.lines["left"].coeffs, self.lines["right"].coeffs
            assert left_coeffs is not None and right_coeffs is not None  # both just measured
            self.lane_width_px = float(polyval(right_coeffs, row) - polyval(left_coeffs, row))
            self.heading_gap = 0.0 if parallel else _slope(right_coeffs - left_coeffs, row)
            self.converging_frames = 0 if parallel else self.converging_frames + 1
            recent = self.lane_width_px if self.recent_width_px is None else self.recent_width_px
            self.recent_width_px = recent + _WIDTH_MEMORY_GAIN * (self.lane_width_px - recent)
        for side, other in PARTNERS:
            line = self.lines[side]
            if accepted[side]:
                continue
            if (accepted[other] and self.lane_width_px is not None
                    and line.frames_since_update < self.config.hold_frames):
                sign = -1.0 if side == "left" else 1.0
                gap = np.r_[0.0, 0.0, self.heading_gap, self.lane_width_px - self.heading_gap * row]
                partner = self.lines[other]
                partner_coeffs, partner_fit = partner.coeffs, partner.last_fit
                assert partner_coeffs is not None and partner_fit is not None  # the partner was just measured
                line.hold(partner_coeffs + sign * gap, partner.measurement_noise(partner_fit))
            else:
                line.miss()
            if line.frames_since_update == self.config.max_lost_frames:
                events.append(f"{side} line lost")
        if all(ln.frames_since_update > max(self.config.hold_frames, self.config.max_lost_frames)
               for ln in self.lines.values()):
            if any(ln.initialized for ln in self.lines.values()):
                events.append("lane lost: search restarted")
            self.reset()

    def _estimate(self, result: SearchResult, accepted: dict[str, bool], events: list[str]) -> LaneEstimate:
        left, right = self.lines["left"], self.lines["right"]
        for line in (left, right):
            line.remember()
        if left.coeffs is None or right.coeffs is None:
            self.departure = self.held_back = None
            return LaneEstimate("none", None, None, None, 0.0, (False, False), tuple(events),
                                lane_index=self.lane_index, confident=False)
        source: Source = result.method if (accepted["left"] or accepted["right"]) else "predicted"
        z = _CONFIDENCE_WEIGHTS[0] + _CONFIDENCE_WEIGHTS[1:] @ self.confidence_features(accepted)
        confidence = float(1.0 / (1.0 + np.exp(-z)))
        if self.heading_gap:
            confidence *= min(self.converging_frames, _CONVERGING_CONFIRM_FRAMES) / _CONVERGING_CONFIRM_FRAMES
        if accepted["left"] and accepted["right"] and confidence >= self.config.min_confidence:
            self.trusted_width_px = self.recent_width_px  # a width to restart the search with, see `_search`
        time_to_crossing_s = self._departure(left, right, events, confidence)
        measurement = self._measure(left.coeffs, right.coeffs)
        return LaneEstimate(source, left.coeffs, right.coeffs, measurement, confidence,
                            (accepted["left"], accepted["right"]), tuple(events),
                            (tuple(left.history), tuple(right.history)),
                            self.lane_index, self.departure, time_to_crossing_s,
                            confidence >= self.config.min_confidence)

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
            left_coeffs, right_coeffs = left.coeffs, right.coeffs
            assert left_coeffs is not None and right_coeffs is not None  # see `_estimate`
            width_px = float(polyval(right_coeffs, row) - polyval(left_coeffs, row))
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
        return 0.0 if fit is None else float(np.sqrt(min(1.0, fit.support_px / self.config.well_supported_pixels)))

    def _fit_quality(self, line: Line) -> float:
        """0..1: the last accepted fit's support (`_support`) over its scatter."""
        fit = line.last_fit
        if fit is None:
            return 0.0
        return self._support(line) / (1.0 + (fit.residual_px / RESIDUAL_REFERENCE_PX) ** 2)

    def _raw_estimate(self, result: SearchResult) -> LaneEstimate:
        """The per-frame detector's answer: fits as measured, no sanity checks."""
        if result.left is None or result.right is None:
            return LaneEstimate("none", None, None, None, 0.0, (False, False), confident=False)
        measurement = self._measure(result.left.coeffs, result.right.coeffs)
        support = min(result.left.support_px, result.right.support_px) / self.config.well_supported_pixels
        confidence = float(min(1.0, support))
        return LaneEstimate(result.method, result.left.coeffs, result.right.coeffs, measurement, confidence,
                            (True, True), confident=confidence >= self.config.min_confidence)

    def _measure(self, left: np.ndarray, right: np.ndarray) -> LaneMeasurement:
        b = self.birdseye
        return measure_lane(left, right, b.vehicle_point, b.canvas_size[1], b.xm_per_px, b.ym_per_px)
