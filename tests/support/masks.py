"""Bird's-eye lane masks drawn from known polynomials, for the search and tracking tests: one
frame's mask (`draw_lane_mask`) and a sequence of a lane drifting on a gentle curve with a dashed
right line (`truth_fits`, `render`). Polynomials are x = f(y) in canvas px; masks are at work
resolution (SCALE of the canvas)."""

from __future__ import annotations

import math

import numpy as np

from lanetrack.geometry.measure import polyval
from lanetrack.tracking.lane_tracker import LaneTracker

SCALE = 0.5
WORK_SHAPE = (360, 640)
DASH_PERIOD, DASH_ON = 150, 50  # canvas px: a 3 m dash in a 12 m period, roughly


def truth_fits(frame: int) -> tuple[np.ndarray, np.ndarray]:
    """A lane drifting slowly sideways on a gentle curve: (left, right) in canvas px."""
    drift = 25 * math.sin(frame / 30)
    bend = 6e-5 * math.sin(frame / 45)
    left = np.array([bend, -2 * bend * 720, 320 + drift + bend * 720**2])
    return left, left + [0, 0, 640]


def render(fits, frame: int, rng: np.random.Generator, *, jitter_px: float = 0.0) -> np.ndarray:
    """Work-resolution mask: solid left line, dashed right line moving down the canvas; each
    painted segment is displaced by `jitter_px` (std), as a real detector's segments are."""
    mask = np.zeros(WORK_SHAPE, np.uint8)
    y = (np.arange(WORK_SHAPE[0]) + 0.5) / SCALE - 0.5
    x = (np.arange(WORK_SHAPE[1]) + 0.5) / SCALE - 0.5
    for index, coeffs in enumerate(fits):
        segment = ((y + 12 * frame) // DASH_PERIOD).astype(int)
        shift = rng.normal(0, jitter_px, segment.max() + 2)[segment - segment.min()] if jitter_px else 0
        on = np.abs(x[None, :] - (polyval(coeffs, y) + shift)[:, None]) <= 7
        if index == 1:
            on &= (((y + 12 * frame) % DASH_PERIOD) < DASH_ON)[:, None]
        mask[on] = 255
    return mask


def run(tracker: LaneTracker, mask: np.ndarray):
    """The lane the tracker reports for one mask: search, then update."""
    return tracker.update(tracker.search(mask))


def draw_lane_mask(shape: tuple[int, int], scale: float, fits: list[np.ndarray], width_px: float = 14,
                   dashed: tuple[int, ...] = (), rng: np.random.Generator | None = None,
                   noise: float = 0.0) -> np.ndarray:
    """A work-resolution bird's-eye mask with lines x = f(y) (canvas px), optionally dashed
    (indices into `fits`) and with a fraction `noise` of random pixels switched on."""
    height, width = shape
    mask = np.zeros(shape, np.uint8)
    y_canvas = (np.arange(height) + 0.5) / scale - 0.5
    x_canvas = (np.arange(width) + 0.5) / scale - 0.5
    for index, coeffs in enumerate(fits):
        center = np.polyval(coeffs, y_canvas)
        on = np.abs(x_canvas[None, :] - center[:, None]) <= width_px / 2
        if index in dashed:
            on &= ((y_canvas // 60) % 3 == 0)[:, None]
        mask[on] = 255
    if noise and rng is not None:
        mask[rng.random(shape) < noise] = 255
    return mask
