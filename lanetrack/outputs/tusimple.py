"""The TuSimple benchmark's output format: one JSON line per frame from a telemetry record.

Records are in the telemetry format (`lanetrack.outputs.telemetry`): a lane boundary is its
`{lane}_x` values at `rows`, None where it was not seen.
"""

from __future__ import annotations

from typing import Any

LANES = ("left", "right")
TUSIMPLE_MISSING = -2


def lane_points(record: dict[str, Any], lane: str) -> dict[int, float]:
    """A telemetry record's points of one lane boundary: x by row, rows without a value left out."""
    values = record.get(f"{lane}_x") or []
    return {int(row): float(x) for row, x in zip(record.get("rows") or [], values) if x is not None}


def tusimple_record(record: dict[str, Any], raw_file: str, run_time_ms: float,
                    h_samples: list[int]) -> dict[str, Any]:
    """One TuSimple benchmark line: lanes' x at h_samples (-2 where missing); empty lanes dropped
    (the official script counts every listed lane as a prediction)."""
    lanes = []
    if record.get("detected"):
        for lane in LANES:
            points = lane_points(record, lane)
            xs = [round(points[row], 1) if row in points else TUSIMPLE_MISSING for row in h_samples]
            if any(x != TUSIMPLE_MISSING for x in xs):
                lanes.append(xs)
    return {"lanes": lanes, "h_samples": [int(h) for h in h_samples], "raw_file": raw_file,
            "run_time": round(float(run_time_ms), 3)}
