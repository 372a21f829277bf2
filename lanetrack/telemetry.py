"""Per-frame telemetry: the typed per-frame record, written as one JSON object per frame (JSON
Lines), nulls where a value is unknown.

The record format is shared with the synthetic ground truth, so `lanetrack eval` can compare
the two directly. See the README for the field list and conventions.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable
from dataclasses import dataclass, fields
from pathlib import Path
from typing import TYPE_CHECKING, Any, Self, TextIO

from lanetrack.outputs import OutputFile, write_error
from lanetrack.signals import finalizing

if TYPE_CHECKING:
    from lanetrack.pipeline import FrameResult

TELEMETRY_DECIMALS = 6


def _finite(value: float | None, decimals: int = TELEMETRY_DECIMALS) -> float | None:
    if value is None or not math.isfinite(value):
        return None
    return round(float(value), decimals)


@dataclass(frozen=True)
class FrameRecord:
    """One frame's telemetry, the fields of the README's table in its order: built from a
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


class TelemetryWriter:
    """JSONL writer with the same temp-then-rename behaviour as the video sink; its target is
    claimed (checked and locked) when it is built."""

    def __init__(self, path: Path | str, *, overwrite: bool = False) -> None:
        self.path = Path(path)
        self._output = OutputFile(self.path, overwrite=overwrite)
        self._file: TextIO  # opened on entering
        self.records_written = 0
        self.final_path: Path | None = None

    def __enter__(self) -> Self:
        try:
            self._file = open(self._output.tmp, "w", encoding="utf-8")
        except OSError as exc:
            self._output.release()
            raise write_error(self.path, exc) from None
        return self

    def write(self, record: dict[str, Any]) -> None:
        try:
            self._file.write(dumps(record) + "\n")
        except OSError as exc:
            raise write_error(self.path, exc) from None
        self.records_written += 1

    def __exit__(self, exc_type, exc, tb) -> None:
        with finalizing():
            try:
                self._file.close()
            except OSError as error:  # the last buffered lines did not fit
                self._output.finish(type(error), 0)
                if exc_type is None:
                    raise write_error(self.path, error) from None
                return
            self.final_path = self._output.finish(exc_type, self.records_written)


def read_records(path: Path | str) -> list[dict[str, Any]]:
    """All records of a JSONL file; a bad line is a ValueError naming its line number."""
    records = []
    with open(path, encoding="utf-8") as handle:
        for number, line in enumerate(handle, 1):
            if line.strip():
                try:
                    records.append(json.loads(line))
                except json.JSONDecodeError as exc:
                    raise ValueError(f"{path}:{number}: not JSON ({exc.msg})") from None
    return records


def write_records(path: Path | str, records: Iterable[dict[str, Any]], *, overwrite: bool = True) -> None:
    with TelemetryWriter(path, overwrite=overwrite) as writer:
        for record in records:
            writer.write(record)

