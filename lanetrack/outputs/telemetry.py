"""Per-frame telemetry: the typed per-frame record, written as one JSON object per frame (JSON
Lines), nulls where a value is unknown.

The record format is shared with the synthetic ground truth, so `lanetrack eval` can compare
the two directly. See docs/telemetry.md for the field list and conventions.
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from pathlib import Path
from typing import Any, Self, TextIO

from lanetrack.frame import dumps
from lanetrack.io.files import OutputFile, write_error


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
        self.final_path = self._output.close(self._file.close, exc_type, self.records_written)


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

