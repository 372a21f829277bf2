"""Lane geometry in meters from canvas-pixel fits: curvature, radius, vehicle offset, lane width.

Conventions (shared with telemetry and ground truth): a fit is a polynomial x = f(y) in canvas
pixels, its coefficients highest power first (the tracker's are cubic, x = D y^3 + A y^2 + B y + C:
a clothoid's curvature changes linearly along the road; a straight-line detector's may have fewer
terms), y growing toward the vehicle. Signed curvature is positive when the road bends to the
right; the offset is positive when the vehicle is right of the lane center. A straight road has
curvature 0 and its radius is reported as MAX_RADIUS_M.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from lanetrack.frame import LaneMeasurement

MAX_RADIUS_M = 100_000.0


def signed_curvature(coeffs: np.ndarray, y_px: float, xm_per_px: float, ym_per_px: float) -> float:
    """Signed curvature (1/m) of x = f(y) at canvas row y_px; positive bends right. f' and f''
    at y_px are rescaled to meters (x and y); plain float arithmetic, as the tracker calls it
    several times a frame."""
    aspect = xm_per_px / ym_per_px  # divided first: ym_per_px**2 can underflow to zero
    slope_px = bend_px = 0.0
    for power, coeff in enumerate(reversed([float(value) for value in coeffs])):
        if power >= 1:
            slope_px += power * coeff * y_px ** (power - 1)
        if power >= 2:
            bend_px += power * (power - 1) * coeff * y_px ** (power - 2)
    slope = slope_px * aspect
    return bend_px * aspect / ym_per_px / (1 + slope * slope) ** 1.5


def radius_from_curvature(curvature_1pm: float) -> float:
    """Unsigned radius (m), MAX_RADIUS_M for a straight line."""
    return float(min(MAX_RADIUS_M, 1.0 / max(abs(curvature_1pm), 1.0 / MAX_RADIUS_M)))


def polyval(coeffs: np.ndarray, y: np.ndarray | float) -> np.ndarray:
    """x of the fit at canvas rows y (Horner's scheme, any degree)."""
    y = np.asarray(y, dtype=np.float64)
    x = coeffs[0]
    for coeff in coeffs[1:]:
        x = x * y + coeff
    return x


WIDTH_SAMPLE_ROWS = 9  # canvas rows, top to bottom, at which the lane width is sampled


def lane_widths_m(left: np.ndarray, right: np.ndarray, canvas_height: int, xm_per_px: float) -> np.ndarray:
    """Lane width (m) at WIDTH_SAMPLE_ROWS rows from the canvas top to its bottom row."""
    return polyval(np.subtract(right, left), _width_rows(canvas_height)) * xm_per_px


@lru_cache(maxsize=8)
def _width_rows(canvas_height: int) -> np.ndarray:
    rows = np.linspace(0, canvas_height, WIDTH_SAMPLE_ROWS)
    rows.flags.writeable = False
    return rows


def measure_lane(left: np.ndarray, right: np.ndarray, vehicle: tuple[float, float], canvas_height: int,
                 xm_per_px: float, ym_per_px: float) -> LaneMeasurement:
    """Curvature of the lane center, offset and width at the vehicle's canvas point `vehicle`.

    The width spread is max-min of the width over the visible canvas rows: a large spread means
    the two fits are not parallel.
    """
    vx, vy = vehicle
    center = (np.asarray(left) + np.asarray(right)) / 2
    curvature = signed_curvature(center, vy, xm_per_px, ym_per_px)
    widths = lane_widths_m(left, right, canvas_height, xm_per_px)
    width_at_vehicle = float((polyval(right, vy) - polyval(left, vy)) * xm_per_px)
    return LaneMeasurement(
        curvature_1pm=curvature,
        radius_m=radius_from_curvature(curvature),
        left_radius_m=radius_from_curvature(signed_curvature(left, vy, xm_per_px, ym_per_px)),
        right_radius_m=radius_from_curvature(signed_curvature(right, vy, xm_per_px, ym_per_px)),
        offset_m=float((vx - polyval(center, vy)) * xm_per_px),
        lane_width_m=width_at_vehicle,
        width_spread_m=float(widths.max() - widths.min()),
        left_base_m=float((polyval(left, vy) - vx) * xm_per_px),
        right_base_m=float((polyval(right, vy) - vx) * xm_per_px),
    )
