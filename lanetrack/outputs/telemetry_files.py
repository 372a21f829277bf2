"""Which format a telemetry file is in, by its extension, and the writer and reader for it:
Apache Parquet for `.parquet` (`lanetrack.outputs.parquet`), JSON Lines otherwise
(`lanetrack.outputs.telemetry`). pyarrow is imported only for a Parquet file, so a JSON Lines
run does not pay its start-up."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

from lanetrack.outputs.telemetry import TelemetryWriter, read_records

if TYPE_CHECKING:
    from lanetrack.outputs.parquet import ParquetTelemetryWriter

TelemetryFormat = Literal["jsonl", "parquet"]
PARQUET_SUFFIXES = (".parquet", ".pq")
REQUIRED_FIELDS = ("frame", "time_s", "source")  # what a report needs (ground truth has them too)


def telemetry_format(path: Path | str) -> TelemetryFormat:
    return "parquet" if Path(path).suffix.lower() in PARQUET_SUFFIXES else "jsonl"


def telemetry_writer(path: Path | str, *, overwrite: bool = False,
                     format: TelemetryFormat | None = None) -> TelemetryWriter | ParquetTelemetryWriter:
    """The writer of a telemetry file: Parquet for `.parquet` (or `format="parquet"`), else JSON Lines."""
    if (format or telemetry_format(path)) == "parquet":
        from lanetrack.outputs.parquet import ParquetTelemetryWriter

        return ParquetTelemetryWriter(path, overwrite=overwrite)
    return TelemetryWriter(path, overwrite=overwrite)


def read_telemetry(path: Path | str) -> list[dict[str, Any]]:
    """The records of a telemetry file in either format; a file that is not telemetry (not
    text, not JSON, records without REQUIRED_FIELDS) is a ValueError naming it."""
    try:
        if telemetry_format(path) == "jsonl":
            records = read_records(path)
        else:
            from lanetrack.outputs.parquet import read_parquet

            records = read_parquet(path)
    except UnicodeDecodeError:
        raise ValueError(f"{path}: not telemetry (not text)") from None
    for number, record in enumerate(records, 1):
        missing = [name for name in REQUIRED_FIELDS if name not in record] if isinstance(record, dict) else ["fields"]
        if missing:
            raise ValueError(f"{path}: record {number} is not lanetrack telemetry (no {', '.join(missing)})")
    return records
