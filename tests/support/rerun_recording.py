"""A saved Rerun recording read back with Rerun's own reader: an entity's rows by frame, and the
static entities."""

from __future__ import annotations

from pathlib import Path

from rerun.chunk import RrdReader


def read_entity(path: Path, entity: str) -> dict[str, list]:
    """All temporal rows of one entity, sorted by frame, as {column: values} (None where a row
    has no value for a column)."""
    rows: list[dict] = []
    for chunk in RrdReader(path).stream().filter(content=entity, is_static=False).to_chunks():
        if chunk.entity_path == entity:
            batch = chunk.to_record_batch()
            names = [name for name in batch.schema.names if name == "frame" or ":" in name]
            columns = {name: batch.column(name).to_pylist() for name in names}
            rows.extend({name: values[i] for name, values in columns.items()} for i in range(batch.num_rows))
    rows.sort(key=lambda row: row["frame"])
    names = {name for row in rows for name in row}
    return {name: [row.get(name) for row in rows] for name in names}


def static_entities(path: Path) -> set[str]:
    return {chunk.entity_path for chunk in RrdReader(path).stream().filter(is_static=True).to_chunks()}
