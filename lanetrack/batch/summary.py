"""The batch summary: `summary.json` (the batch figures and every video's row) and `summary.csv`
(one row per video) in OUTDIR, and the figures of a run.

The JSON is claimed before any work (a second batch on the same folder is refused) and written
under a temporary name; the CSV beside it is written whole, under its own temporary name.
"""

from __future__ import annotations

import csv
import io
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from lanetrack.io.files import OutputFile, write_error, write_text_output

SUMMARY_JSON, SUMMARY_CSV = "summary.json", "summary.csv"
CSV_COLUMNS = (
    "input", "name", "output", "telemetry", "status", "error", "warning", "frames", "measured_frames", "predicted_frames", "none_frames",
    "duration_s", "offset_abs_mean_m", "offset_abs_p95_m", "lane_width_median_m", "curvature_min_1pm",
    "curvature_max_1pm", "events_total", "events", "fps", "cpu_ms_per_frame", "core_hours_per_video_hour", "preset",
    "fit_warnings",
)


def run_figures(rows: Sequence[dict[str, Any]], wall_s: float) -> dict[str, Any]:
    """The batch figures of the videos one run processed: frames, FPS over the whole run
    (`wall_s`) and from the first video's start to the last one's end (leaving out the start of
    the workers or of Ray), and the CPU of the videos done (workers and their ffmpeg processes):
    seconds, ms a frame, and core-hours per hour of video, what a fleet costs."""
    frames = sum(row.get("frames") or 0 for row in rows)
    spans = [(row["started_at"], row["finished_at"]) for row in rows if "started_at" in row]
    working_s = max(end for _, end in spans) - min(start for start, _ in spans) if spans else 0.0
    done = [row for row in rows if row["status"] == "done"]
    cpu_s, video_s = sum(row["cpu_s"] for row in done), sum(row["duration_s"] or 0 for row in done)
    done_frames = sum(row["frames"] or 0 for row in done)
    return {
        "frames": frames, "fps": round(frames / wall_s, 1) if frames and wall_s else None,
        "processing_fps": round(frames / working_s, 1) if frames and working_s else None,
        "cpu_s": round(cpu_s, 1), "cpu_ms_per_frame": round(1e3 * cpu_s / done_frames, 2) if done_frames else None,
        "core_hours_per_video_hour": round(cpu_s / video_s, 3) if video_s else None,
    }


def _csv_cell(value: Any) -> Any:
    if isinstance(value, dict):
        return "; ".join(f"{key}={count}" for key, count in value.items())
    if isinstance(value, list):  # messages with semicolons of their own
        return " | ".join(map(str, value))
    return "" if value is None else value


def claim_batch(outdir: Path | str) -> OutputFile:
    """Claim OUTDIR's `summary.json` for this batch, before any work: a second batch on the same
    folder is refused (naming the first one's pid) instead of redoing the same videos beside it."""
    return OutputFile(Path(outdir) / SUMMARY_JSON, overwrite=True)


def write_batch_summary(claim: OutputFile, rows: Sequence[dict[str, Any]], batch: dict[str, Any]) -> tuple[Path, Path]:
    """`summary.json` (the batch figures and every row; into the file `claim_batch` claimed) and
    `summary.csv` (one row per video) beside it."""
    json_path, csv_path = claim.path, claim.path.with_name(SUMMARY_CSV)
    try:
        claim.tmp.write_text(json.dumps({"batch": batch, "videos": list(rows)}, indent=1) + "\n", encoding="utf-8")
    except OSError as exc:
        claim.finish(OSError, 0)
        raise write_error(json_path, exc) from None
    claim.finish(None, 1)
    text = io.StringIO()
    writer = csv.DictWriter(text, CSV_COLUMNS, extrasaction="ignore", lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({column: _csv_cell(row.get(column)) for column in CSV_COLUMNS})
    write_text_output(csv_path, text.getvalue(), overwrite=True)
    return json_path, csv_path
