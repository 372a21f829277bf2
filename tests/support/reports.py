"""Inputs of the report tests: a real run's telemetry with a departure warning, a lane change and
a lost lane put in (JSON Lines and Parquet), and summary rows as `batch` writes them."""

from __future__ import annotations

from pathlib import Path

from lanetrack.config import SAMPLE_VIDEO
from lanetrack.engine.session import track
from lanetrack.outputs.parquet import ParquetTelemetryWriter
from lanetrack.outputs.telemetry import write_records

FRAMES = 40
DEPARTURE, LANE_CHANGE, LOST = 10, 25, 30  # positions of the events put into a real run's telemetry


def with_events(records: list[dict]) -> list[dict]:
    """A real run's records with a departure warning, a lane change and a lost lane put in."""
    for position in range(DEPARTURE, DEPARTURE + 6):
        records[position]["departure"] = "left"
    records[DEPARTURE]["events"] = ["departure warning left: line in 0.8 s"]
    records[LANE_CHANGE]["events"] = ["lane change right"]
    records[LOST]["events"] = ["lane lost: search restarted"]
    for position in range(LOST, LOST + 3):
        records[position].update(source="none", detected=False, offset_m=None, lane_width_m=None, curvature_1pm=None)
    return records


def event_telemetry(folder: Path) -> Path:
    """FRAMES of the embedded sample with the events put in, as `run.jsonl` and `run.parquet`
    in `folder`; the JSON Lines file."""
    records = with_events([result.record.to_dict() for result in track(SAMPLE_VIDEO, frames=FRAMES)])
    write_records(folder / "run.jsonl", records)
    with ParquetTelemetryWriter(folder / "run.parquet") as writer:
        for record in records:
            writer.write(record)
    return folder / "run.jsonl"


def batch_rows(outdir: Path, count: int) -> list[dict]:
    """Summary rows as `batch` writes them, a page for every done video, every tenth failed."""
    rows = []
    for index in range(count):
        name = f"car{index % 7}/drive{index:03d}"
        telemetry = outdir / f"{name}.jsonl"
        if index % 10 == 3:
            rows.append({"input": f"/videos/{name}.mp4", "name": f"{name}.mp4", "status": "failed",
                         "error": "cannot read video: moov atom not found"})
            continue
        (outdir / f"{name}.report.html").parent.mkdir(parents=True, exist_ok=True)
        (outdir / f"{name}.report.html").write_text("<!DOCTYPE html><title>video</title>")
        rows.append({
            "input": f"/videos/{name}.mp4", "name": f"{name}.mp4", "status": "skipped" if index % 10 == 5 else "done",
            "error": None, "warning": None, "fit_warnings": ["lanes measured on 40% of the frames"] if index % 9 == 0 else None,
            "frames": 1500, "measured_frames": 1500 - 11 * index, "predicted_frames": 11 * index, "none_frames": 0,
            "duration_s": 60.0, "offset_abs_p95_m": 0.2 + index / 200, "lane_width_median_m": 3.5 + index / 500,
            "events": {"departure warning left": index % 4, "lane change right": index % 3, "line lost": 2},
            "outputs": {"telemetry": str(telemetry), "video": None},
        })
    return rows
