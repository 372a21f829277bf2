"""Telemetry as Apache Parquet: the `FrameRecord` fields as typed columns, one row per frame.

The columns are those of the JSON Lines telemetry, in its order, with Arrow types: whole numbers
int64 (`lane_index` int32), measurements float64 (null where unknown, never NaN), `source` and
`departure` strings, `events` a list of strings, `rows` a list of int32, `left_x` / `right_x`
lists of nullable float64, and `timings_ms` a struct with one float64 field per stage (null
where a stage did not run, e.g. `overlay` without a video). A batch's dataset
(`write_batch_dataset`) is one file with a `video` column first (the video's relative name),
one row group per video.

`ParquetTelemetryWriter` behaves as the JSONL `TelemetryWriter`: its target is claimed when it
is built, it writes into a hidden temporary file and takes its name when closed after a clean
run; after Ctrl+C the row groups written so far are closed into a readable `NAME.partial.parquet`.
`lanetrack.outputs.telemetry_files` picks the format by the file's extension.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from functools import partial
from pathlib import Path
from typing import Any, Self

import pyarrow as pa
import pyarrow.parquet as pq

from lanetrack.frame import RECORD_FIELDS, STAGES
from lanetrack.io.files import OutputFile, write_error

ROW_GROUP_FRAMES = 4096  # frames buffered before a row group is written: bounds memory on long runs
COMPRESSION = "zstd"

_FLOAT = pa.float64()
RECORD_TYPES: dict[str, pa.DataType] = {
    "frame": pa.int64(), "time_s": _FLOAT, "detected": pa.bool_(), "source": pa.string(),
    "curvature_1pm": _FLOAT, "radius_m": _FLOAT, "left_radius_m": _FLOAT, "right_radius_m": _FLOAT,
    "offset_m": _FLOAT, "lane_width_m": _FLOAT, "left_base_m": _FLOAT, "right_base_m": _FLOAT,
    "confidence": _FLOAT, "lane_index": pa.int32(), "departure": pa.string(), "time_to_crossing_s": _FLOAT,
    "events": pa.list_(pa.string()), "timings_ms": pa.struct([(stage, _FLOAT) for stage in STAGES]),
    "latency_ms": _FLOAT, "rows": pa.list_(pa.int32()), "left_x": pa.list_(_FLOAT), "right_x": pa.list_(_FLOAT),
}
if tuple(RECORD_TYPES) != RECORD_FIELDS:  # a field added to FrameRecord needs its column type here
    raise RuntimeError("the Parquet columns do not match lanetrack.frame.FrameRecord's fields")
SCHEMA = pa.schema(list(RECORD_TYPES.items()))
BATCH_SCHEMA = pa.schema([("video", pa.string()), *RECORD_TYPES.items()])


def records_table(records: Sequence[dict[str, Any]], video: str | None = None) -> pa.Table:
    """Telemetry records (dicts as `FrameRecord.to_dict` makes them) as a typed table; with
    `video`, the batch dataset's `video` column first."""
    columns = {name: [record.get(name) for record in records] for name in RECORD_FIELDS}
    table = pa.table(columns, schema=SCHEMA)
    if video is None:
        return table
    return table.add_column(0, pa.field("video", pa.string()), pa.array([video] * len(records), pa.string()))


def table_records(table: pa.Table) -> list[dict[str, Any]]:
    """The records of a telemetry table as the JSONL gives them: stages that did not run are
    left out of `timings_ms` rather than null."""
    records = table.to_pylist()
    for record in records:
        timings = record.get("timings_ms")
        if timings is not None:
            record["timings_ms"] = {stage: ms for stage, ms in timings.items() if ms is not None}
    return records


class ParquetTelemetryWriter:
    """Parquet writer with the JSONL writer's interface and temp-then-rename behaviour."""

    def __init__(self, path: Path | str, *, overwrite: bool = False) -> None:
        self.path = Path(path)
        self._output = OutputFile(self.path, overwrite=overwrite)
        self._writer: pq.ParquetWriter  # opened on entering
        self._pending: list[dict[str, Any]] = []
        self.records_written = 0
        self.final_path: Path | None = None

    def __enter__(self) -> Self:
        try:
            self._writer = pq.ParquetWriter(self._output.tmp, SCHEMA, compression=COMPRESSION)
        except OSError as exc:
            self._output.release()
            raise write_error(self.path, exc) from None
        return self

    def write(self, record: dict[str, Any]) -> None:
        self._pending.append(record)
        self.records_written += 1
        if len(self._pending) >= ROW_GROUP_FRAMES:
            self._flush()

    def _flush(self) -> None:
        try:
            self._write_pending()
        except OSError as exc:
            raise write_error(self.path, exc) from None

    def _write_pending(self) -> None:
        if self._pending:
            self._writer.write_table(records_table(self._pending))
            self._pending = []

    def __exit__(self, exc_type, exc, tb) -> None:
        keep = exc_type is None or issubclass(exc_type, KeyboardInterrupt)  # keep what was produced
        self.final_path = self._output.close(partial(self._close, keep), exc_type, self.records_written)

    def _close(self, keep: bool) -> None:
        try:
            if keep:
                self._write_pending()
        finally:
            self._writer.close()  # the footer: without it nothing is readable


def read_parquet(path: Path | str) -> list[dict[str, Any]]:
    """The records of a Parquet telemetry file; a file that is not Parquet is a ValueError naming it."""
    try:
        table = pq.read_table(path)
    except pa.ArrowException as exc:
        raise ValueError(f"{path}: not a Parquet file ({' '.join(str(exc).split())})") from None
    return table_records(table)


def write_batch_dataset(path: Path, videos: Iterable[tuple[str, Iterable[dict[str, Any]]]]) -> Path | None:
    """One Parquet file of every video's telemetry (`(name, records)` pairs, read one video at a
    time), a row group per video; where it is now (`OutputFile.finish`)."""
    output = OutputFile(path, overwrite=True)
    written = 0
    try:
        with pq.ParquetWriter(output.tmp, BATCH_SCHEMA, compression=COMPRESSION) as writer:
            for name, records in videos:
                writer.write_table(records_table(list(records), video=name))
                written += 1
    except BaseException as exc:
        output.finish(type(exc), written)
        if isinstance(exc, OSError):
            raise write_error(path, exc) from None
        raise
    return output.finish(None, written)
