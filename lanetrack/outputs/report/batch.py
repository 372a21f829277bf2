"""A batch's report page (OUTDIR/report.html): every video's row of the batch summary in one
sortable table, linking to each video's own page, and the distributions across the videos.

Built from the summary rows alone (what `summary.json` holds), so it costs milliseconds per video
and stays small: a hundred videos make a page of a few hundred kB. Departure warnings and lane
changes are the rows' event counts of those kinds; a video's warnings are the decoder's
(`warning`) and the preset's misfits (`fit_warnings`), their text in the cell's tooltip.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from lanetrack.outputs.report.page import Cell, Column, document, escape, figures_list, number, table, write_page
from lanetrack.outputs.report.video import report_path

BATCH_REPORT = "report.html"
COLUMNS = (Column("video"), Column("status"), Column("reason"), Column("frames", numeric=True),
           Column("measured", numeric=True), Column("|offset| p95 (m)", numeric=True),
           Column("departure warnings", numeric=True), Column("lane changes", numeric=True),
           Column("warnings", numeric=True))


def _count(row: dict[str, Any], kind: str) -> int | None:
    events = row.get("events")
    if not isinstance(events, dict):
        return None
    return sum(count for name, count in events.items() if name.startswith(kind))


def _measured(row: dict[str, Any]) -> float | None:
    frames, measured = row.get("frames"), row.get("measured_frames")
    return 100 * measured / frames if frames and measured is not None else None


def _per_minute(row: dict[str, Any], kind: str) -> float | None:
    count, duration_s = _count(row, kind), row.get("duration_s")
    return 60 * count / duration_s if count is not None and duration_s else None


def _warnings(row: dict[str, Any]) -> list[str]:
    return [*([row["warning"]] if row.get("warning") else []), *(row.get("fit_warnings") or [])]


def telemetry_of(row: dict[str, Any]) -> Path | None:
    path = (row.get("outputs") or {}).get("telemetry")
    return Path(path) if path else None


def video_name(row: dict[str, Any], outdir: Path) -> str:
    """The video as the batch named it (its path under OUTDIR, without the extension)."""
    telemetry = telemetry_of(row)
    if telemetry is not None and telemetry.is_relative_to(outdir):
        return telemetry.relative_to(outdir).with_suffix("").as_posix()
    return Path(str(row.get("name") or row.get("input"))).with_suffix("").as_posix()  # a worker that died


def _video_cell(row: dict[str, Any], outdir: Path) -> Cell:
    name, telemetry = video_name(row, outdir), telemetry_of(row)
    # a failed video's page (if any) is of an earlier run
    page = report_path(telemetry) if telemetry is not None and row["status"] != "failed" else None
    if page is None or not page.is_file():
        return Cell(name, name)
    link = Path(os.path.relpath(page, outdir)).as_posix()
    return Cell(f'<a href="{escape(link)}">{escape(name)}</a>', name, html=True)


def _row(row: dict[str, Any], outdir: Path) -> list[Cell]:
    warnings = _warnings(row)
    departures, changes = _count(row, "departure warning"), _count(row, "lane change")
    shown = f'<span title="{escape(" | ".join(warnings))}">{len(warnings)}</span>' if warnings else "0"
    return [
        _video_cell(row, outdir), Cell(row["status"], row["status"]), Cell(row.get("error") or "", row.get("error")),
        Cell(str(row.get("frames") or "–"), row.get("frames")), number(_measured(row), 1, " %"),
        number(row.get("offset_abs_p95_m")),
        Cell("–" if departures is None else str(departures), departures),
        Cell("–" if changes is None else str(changes), changes), Cell(shown, len(warnings), html=True),
    ]


def _headline(rows: Sequence[dict[str, Any]], batch: dict[str, Any]) -> list[tuple[str, str]]:
    done = [row for row in rows if row["status"] != "failed"]
    hours = sum(row.get("duration_s") or 0 for row in done) / 3600
    frames = sum(row.get("frames") or 0 for row in done)
    measured = sum(row.get("measured_frames") or 0 for row in done)
    return [
        ("videos", str(len(rows))), ("failed", str(sum(row["status"] == "failed" for row in rows))),
        ("hours of video", f"{hours:.2f}"), ("frames", str(frames)),
        ("measured", f"{100 * measured / frames:.1f} %" if frames else "–"),
        ("departure warnings", str(sum(_count(row, "departure warning") or 0 for row in done))),
        ("lane changes", str(sum(_count(row, "lane change") or 0 for row in done))),
        ("preset misfits", str(sum(bool(row.get("fit_warnings")) for row in rows))),
        *([("processing FPS", str(batch["fps"]))] if batch.get("fps") else []),
    ]


def render(rows: Sequence[dict[str, Any]], batch: dict[str, Any], outdir: Path) -> str:
    """The batch page of summary `rows` (and the batch's own figures) of the batch in `outdir`."""
    from lanetrack.outputs.report.plots import histograms_svg  # matplotlib only when a page is drawn

    outdir = Path(os.path.abspath(outdir))
    done = [row for row in rows if row["status"] != "failed"]
    plots = histograms_svg([
        ("measured (% of frames)", [_measured(row) for row in done]),
        ("|offset| p95 (m)", [row.get("offset_abs_p95_m") for row in done]),
        ("lane width, median (m)", [row.get("lane_width_median_m") for row in done]),
        ("departure warnings per minute", [_per_minute(row, "departure warning") for row in done]),
    ])
    order = sorted(rows, key=lambda row: (row["status"] != "failed", video_name(row, outdir)))  # failures first
    body = "".join([
        figures_list(_headline(rows, batch)),
        "<h2>Across the videos</h2>", plots,
        f"<h2>Videos ({len(rows)})</h2><p>Click a column to sort; a video's name opens its page.</p>",
        table(COLUMNS, [_row(row, outdir) for row in order], row_classes=[row["status"] for row in order]),
    ])
    started = batch.get("started")
    subtitle = f"lanetrack batch report, preset {batch.get('preset', '?')}" + (f", started {started}" if started else "")
    return document(f"Batch {outdir.name}", subtitle, body)


def write_batch_report(outdir: Path, rows: Sequence[dict[str, Any]], batch: dict[str, Any]) -> Path:
    """OUTDIR/report.html (rewritten with every batch)."""
    return write_page(Path(outdir) / BATCH_REPORT, render(rows, batch, Path(outdir)), overwrite=True)
