"""The per-line Kalman filter: `Line`, one lane boundary's cubic and its per-frame rates.

Each line's state is a cubic x = d u^3 + a u^2 + b u + c in canvas pixels about the canvas's
bottom row (u = y - that row) and the four coefficients' per-frame rates, with a
constant-velocity model. d is the change of curvature along the road (a clothoid's), so the
curvature the tracker reports at the vehicle is the road's there, extrapolated the few meters
from the nearest row seen, not the average over the look-ahead, which leads the vehicle by a
second in a curve transition. Measurement noise grows when a fit rests on few pixels or fits
them badly, so weak evidence moves the state less. `lanetrack.tracking.lane_tracker` decides
which measurements a line gets.
"""

from __future__ import annotations

import copy
from collections import deque
from dataclasses import dataclass, field

import numpy as np
from filterpy.kalman import KalmanFilter

from lanetrack.config import TrackingConfig
from lanetrack.frame import LineFit, Side
from lanetrack.geometry.measure import polyval, signed_curvature

COEFFS = 4
STATE_DIM = 2 * COEFFS
POSITION = COEFFS - 1  # c, the line's x at the vehicle row
SHARED = np.r_[0:POSITION, COEFFS:STATE_DIM]  # state indices of the shape (d, a, b) and every rate
HEADING = POSITION - 1  # b, the line's direction at the vehicle row
SHARED_BEND = np.r_[0:HEADING, COEFFS:STATE_DIM]  # the bend (d, a) and every rate: lines that converge
# A fitted internal, not a setting: the confidence features (lanetrack.tracking.lane_tracker)
# and their weights were fitted with it (scripts/fit_confidence.py); changing it uncalibrates them.
# A fit whose pixels scatter by this much (canvas px rms) has its measurement noise doubled and
# its quality (a confidence feature) halved: about twice a clean line's scatter (half its width).
RESIDUAL_REFERENCE_PX = 8.0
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
    config: TrackingConfig
    vehicle: tuple[float, float]
    scale_m: tuple[float, float]
    pivot_y: float
    kf: KalmanFilter | None = None
    last_fit: LineFit | None = None
    frames_since_update: int = 0
    history: deque = field(init=False, repr=False)
    bias: np.ndarray = field(init=False, repr=False)  # smoothed normalized innovation of (d, a, b, c)

    def __post_init__(self) -> None:
        self.history = deque(maxlen=self.config.history)
        self.bias = np.zeros(COEFFS)
        self._to_pivot = pivot_transform(self.pivot_y)
        self._from_pivot = np.linalg.inv(self._to_pivot)
        self._base_noise = np.diag(np.square(self.config.measurement_noise))
        self._base_process = np.diag(np.square([*self.config.process_noise, *self.config.rate_noise]))

    @property
    def curvature_1pm(self) -> float | None:
        """Signed curvature of the filtered line at the vehicle (positive bends right)."""
        coeffs = self.coeffs
        return None if coeffs is None else signed_curvature(coeffs, self.vehicle[1], *self.scale_m)

    @property
    def base_m(self) -> float | None:
        """Lateral position of the filtered line relative to the vehicle (left negative)."""
        coeffs = self.coeffs
        return None if coeffs is None else float((polyval(coeffs, self.vehicle[1]) - self.vehicle[0]) * self.scale_m[0])

    @property
    def initialized(self) -> bool:
        return self.kf is not None

    @property
    def tracked(self) -> bool:
        """Initialized and measured within `max_lost_frames`: its prediction can be searched around
        and gate measurements (otherwise the line counts as lost)."""
        return self.kf is not None and self.frames_since_update < self.config.max_lost_frames

    @property
    def filter(self) -> KalmanFilter:
        """The filter of an initialized line (its callers have checked that it is)."""
        assert self.kf is not None, f"the {self.side} line has no filter yet"
        return self.kf

    @property
    def coeffs(self) -> np.ndarray | None:
        return None if self.kf is None else self._from_pivot @ self.kf.x[:COEFFS, 0]

    def measurement_noise(self, fit: LineFit) -> np.ndarray:
        """R (pivot form) for a fit: the configured noise of a well-supported fit, inflated when
        the fit rests on less mask area or its pixels scatter around the curve."""
        support = max(1.0, self.config.well_supported_pixels / max(fit.support_px, 1.0))
        scatter = 1.0 + (fit.residual_px / RESIDUAL_REFERENCE_PX) ** 2
        noise = self._base_noise * min(max(support * scatter, 1.0), _MAX_NOISE_INFLATION)
        if fit.covariance is not None:  # what the pixels' spread leaves unsure, correlations kept
            noise = noise + self._to_pivot @ fit.covariance @ self._to_pivot.T
        return noise

    def _fold_in(self, coeffs: np.ndarray, r: np.ndarray) -> None:
        z = self._to_pivot @ coeffs
        if self.kf is None:
            kf = KalmanFilter(dim_x=STATE_DIM, dim_z=COEFFS)
            eye, zeros = np.eye(COEFFS), np.zeros((COEFFS, COEFFS))
            kf.F = np.block([[eye, eye], [zeros, eye * self.config.rate_damping]])
            kf.H = np.hstack([eye, zeros])
            kf.Q = self._base_process.copy()
            kf.x = np.r_[z, np.zeros(COEFFS)].reshape(-1, 1)
            kf.P = np.block([[r, zeros],
                             [zeros, np.diag(np.square(self.config.rate_noise) * _INITIAL_RATE_VARIANCE)]])
            self.kf = kf
        else:
            innovation = z - self.kf.x[:COEFFS, 0]
            spread = np.sqrt(np.diag(self.kf.P)[:COEFFS] + np.diag(r))
            self.bias += self.config.innovation_smoothing * (innovation / spread - self.bias)
            self.kf.update(z, R=r)

    def predict(self) -> None:
        if self.kf is not None:
            # a filter that lags (in a clothoid, a lane change) sees innovations of one sign, white
            # noise does not: a coefficient whose smoothed innovation is beyond manoeuvre_level
            # standard deviations gets its process noise scaled by the square, so it catches up
            inflation = np.clip(np.square(self.bias / self.config.manoeuvre_level), 1.0, self.config.max_process_inflation)
            self.kf.Q = self._base_process * np.tile(inflation, 2)[:, None]
            self.kf.predict()

    def gate_distance(self, fit: LineFit) -> float:
        """Squared Mahalanobis distance of a fit from the prediction."""
        innovation = self._to_pivot @ fit.coeffs - self.filter.x[:COEFFS, 0]
        covariance = self.filter.P[:COEFFS, :COEFFS] + self.measurement_noise(fit)
        return float(innovation @ np.linalg.solve(covariance, innovation))

    def accept(self, fit: LineFit) -> None:
        self._fold_in(fit.coeffs, self.measurement_noise(fit))
        self.last_fit = fit
        self.frames_since_update = 0

    def hold(self, coeffs: np.ndarray, noise: np.ndarray) -> None:
        """Pseudo-measurement (pivot-form noise) for a lost line, e.g. the other line shifted by
        the lane width, with the noise of the measurement it was derived from (inflated)."""
        self._fold_in(coeffs, noise * self.config.hold_noise_inflation)
        self.frames_since_update += 1

    def miss(self) -> None:
        if self.kf is not None:
            self.kf.update(None)
        self.frames_since_update += 1

    def adopt(self, other: Line, shift_px: float = 0.0) -> None:
        """Take over `other`'s filter shifted sideways by `shift_px`: on a lane change the crossed
        line becomes the other side of the new lane (no shift) and the new lane's far line starts
        one lane width beyond it (shifted, with its position less certain until it is measured)."""
        kf = copy.deepcopy(other.filter)
        if shift_px:
            kf.x[POSITION, 0] += shift_px
            kf.P[POSITION, POSITION] += self.config.lane_change_position_std_px**2
        self.kf, self.last_fit, self.frames_since_update = kf, other.last_fit, other.frames_since_update
        self.bias = other.bias.copy()
        self.history.clear()

    @property
    def position_rate_px(self) -> float:
        """How fast the line moves sideways at the vehicle row, canvas px per frame (the filter's
        rates carried to that row): the vehicle's lateral motion relative to the lane, negated."""
        return float(polyval(self._from_pivot @ self.filter.x[COEFFS:, 0], self.vehicle[1]))

    def remember(self) -> None:
        if self.kf is not None:
            self.history.append(self.coeffs)

    def reset(self) -> None:
        self.kf, self.last_fit, self.frames_since_update = None, None, 0
        self.bias = np.zeros(COEFFS)
        self.history.clear()
