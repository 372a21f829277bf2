"""The frame's types: what every layer hands to the next, from a source's `Frame` to the
`FrameResult` the sinks write and its telemetry `FrameRecord`.

This module sits at the bottom of the package: it imports nothing of lanetrack, and every layer
imports its types from here. Conventions: fits are polynomials x = f(y) in bird's-eye canvas
pixels, highest power first, y growing toward the vehicle; lateral positions are meters, left
negative; a value that is unknown is None, never NaN.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field, fields
from functools import cached_property
from typing import Any, Literal

import numpy as np

Side = Literal["left", "right"]
SearchMethod = Literal["sliding_window", "look_ahead", "hough"]
Source = Literal["sliding_window", "look_ahead", "hough", "predicted", "none"]
# Timed per frame: the pipeline's four stages, then "overlay" when the run loop draws.
STAGES = ("warp", "threshold", "search", "track", "overlay")
TELEMETRY_DECIMALS = 6


@dataclass(frozen=True)
class LinePixels:
    """Canvas-pixel coordinates of the mask pixels assigned to one line (float32, sorted by y)."""

    x: np.ndarray
    y: np.ndarray

    def __len__(self) -> int:
        return len(self.x)


@dataclass(frozen=True)
class LineFit:
    """A measured cubic fit of one line and how well the pixels support it.

    `support_px` is the mask area behind the fit in canvas pixels (work pixels / scale^2), so it
    does not depend on the resolution the mask was computed at.
    """

    coeffs: np.ndarray
    support_px: float
    residual_px: float
    y_span: float
    # of the coefficients, from the spread of the pixels along the line and their scatter (see
    # `_covariance`); None when the shape was not fitted here (`fit_offset`)
    covariance: np.ndarray | None = None
    # the line's own fit when `coeffs` has the shape shared with the other line: what its pixels
    # say alone, for the lane checks (two fits of one shape are parallel by construction)
    alone: np.ndarray | None = None

    @property
    def own_coeffs(self) -> np.ndarray:
        return self.coeffs if self.alone is None else self.alone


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


@dataclass(frozen=True)
class LaneMeasurement:
    """Metric description of the lane at the vehicle; line bases are lateral positions of the
    lines relative to the vehicle (left negative)."""

    curvature_1pm: float
    radius_m: float
    left_radius_m: float
    right_radius_m: float
    offset_m: float
    lane_width_m: float
    width_spread_m: float
    left_base_m: float
    right_base_m: float


@dataclass(frozen=True)
class LaneEstimate:
    """What the tracker reports for one frame (canvas-pixel fits, metric measurement)."""

    source: Source
    left: np.ndarray | None
    right: np.ndarray | None
    measurement: LaneMeasurement | None
    confidence: float
    accepted: tuple[bool, bool]
    events: tuple[str, ...] = ()
    history: tuple[tuple[np.ndarray, ...], tuple[np.ndarray, ...]] = ((), ())  # recent filtered fits
    lane_index: int = 0  # lanes moved since the start: -1 per change to the left, +1 to the right
    departure: Side | None = None  # the line a wheel is over or will reach within departure_time_s
    time_to_crossing_s: float | None = None  # until a wheel reaches the line it moves toward
    confident: bool = True  # confidence at least tracking.min_confidence: drawn solid, departures warned of

    @property
    def detected(self) -> bool:
        return self.left is not None and self.right is not None


@dataclass(frozen=True)
class Frame:
    """One input frame (BGR, read-only when decoded) and where it came from."""

    index: int
    time_s: float
    image: np.ndarray
    arrival_s: float
    events: tuple[str, ...] = ()


@dataclass(frozen=True)
class FrameResult:
    """Everything one frame produced. Images are owned by the result (safe to keep)."""

    index: int  # the frame's index in its source
    time_s: float
    arrival_s: float  # when the source produced the frame (perf_counter seconds)
    frame: np.ndarray
    mask: np.ndarray  # the bird's-eye threshold mask at the work scale (Hough: the input frame's edges)
    search: SearchResult
    lane: LaneEstimate
    boundaries: tuple[np.ndarray, np.ndarray] | None  # left and right polylines in input pixels
    rows: np.ndarray  # input rows of the telemetry's boundary samples
    left_x: list[float | None]
    right_x: list[float | None]
    timings_ms: dict[str, float]
    events: tuple[str, ...] = ()  # before this frame: the source's (reconnects), then the loop's (drops)
    # filled in by the run loop (`lanetrack.engine.loop`): its pace, the drawing when it annotates, the
    # frames the source dropped so far and the milliseconds from the frame's arrival to its sinks
    fps: float | None = None
    annotated: np.ndarray | None = None
    minimap: np.ndarray | None = None
    dropped: int = 0
    latency_ms: float | None = None

    @cached_property
    def record(self) -> FrameRecord:
        """The frame's telemetry, built once however many sinks write it."""
        return frame_record(self)


def _finite(value: float | None, decimals: int = TELEMETRY_DECIMALS) -> float | None:
    if value is None or not math.isfinite(value):
        return None
    return round(float(value), decimals)


@dataclass(frozen=True)
class FrameRecord:
    """One frame's telemetry, the fields of docs/telemetry.md's table in its order: built from a
    `FrameResult` by `frame_record` (the one place), written by `to_dict` / `to_json`. Unknown
    values are None (never NaN); values are rounded as they are written."""

    frame: int
    time_s: float | None
    detected: bool
    source: str
    curvature_1pm: float | None
    radius_m: float | None
    left_radius_m: float | None
    right_radius_m: float | None
    offset_m: float | None
    lane_width_m: float | None
    left_base_m: float | None
    right_base_m: float | None
    confidence: float
    lane_index: int
    departure: str | None
    time_to_crossing_s: float | None
    events: tuple[str, ...]
    timings_ms: dict[str, float]
    latency_ms: float | None
    rows: tuple[int, ...]
    left_x: tuple[float | None, ...]
    right_x: tuple[float | None, ...]

    def to_dict(self) -> dict[str, Any]:
        """The JSON object (lists where the record has tuples)."""
        record = {name: getattr(self, name) for name in RECORD_FIELDS}
        for name in LIST_FIELDS:
            record[name] = list(record[name])
        return record

    def to_json(self) -> str:
        return dumps(self.to_dict())


RECORD_FIELDS = tuple(field.name for field in fields(FrameRecord))
LIST_FIELDS = ("events", "rows", "left_x", "right_x")
def frame_record(result: FrameResult) -> FrameRecord:
    """The telemetry of one frame's result."""
    lane, m = result.lane, result.lane.measurement
    return FrameRecord(
        frame=result.index,
        time_s=_finite(result.time_s),
        detected=lane.detected,
        source=lane.source,
        curvature_1pm=_finite(m.curvature_1pm, 8) if m else None,
        radius_m=_finite(m.radius_m, 2) if m else None,
        left_radius_m=_finite(m.left_radius_m, 2) if m else None,
        right_radius_m=_finite(m.right_radius_m, 2) if m else None,
        offset_m=_finite(m.offset_m, 4) if m else None,
        lane_width_m=_finite(m.lane_width_m, 4) if m else None,
        left_base_m=_finite(m.left_base_m, 4) if m else None,
        right_base_m=_finite(m.right_base_m, 4) if m else None,
        confidence=_finite(lane.confidence, 4) or 0.0,
        lane_index=lane.lane_index,
        departure=lane.departure,
        time_to_crossing_s=_finite(lane.time_to_crossing_s, 3),
        events=(*lane.events, *result.events),
        timings_ms={stage: round(ms, 3) for stage, ms in result.timings_ms.items()},
        latency_ms=_finite(result.latency_ms, 3),
        rows=tuple(result.rows.tolist()),
        left_x=tuple(result.left_x),
        right_x=tuple(result.right_x),
    )


def dumps(record: dict[str, Any]) -> str:
    return json.dumps(record, allow_nan=False, separators=(",", ":"))
