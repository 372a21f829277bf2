"""A video's report page: how a drive went, from its telemetry (JSON Lines or Parquet).

The page has the run's headline figures, one plot over time (where the lane was measured,
predicted or not known; offset, lane width, curvature and confidence; departure warnings shaded
and lane changes marked), thumbnails of the annotated MP4 at those events and where the lane was
lost, and the table of notable events. The annotated MP4 is the one given, else
`<stem>_lanes.mp4` beside the telemetry (the name `batch` gives it), else there are no thumbnails.
A frame's source is "measured" when a measurement was used (sliding_window, look_ahead, hough).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from lanetrack.outputs.report.page import Column, Cell, document, escape, figures_list, table, write_page
from lanetrack.outputs.report.thumbnails import spread, thumbnails
from lanetrack.outputs.telemetry_files import read_telemetry
from lanetrack.text import counted

REPORT_SUFFIX = ".report.html"
# events worth a row in the page's table (the rest, e.g. a rejected measurement, are routine)
NOTABLE_EVENTS = ("departure warning", "lane change", "lane lost", "line lost", "line recovered", "dropped",
                  "stream ended", "reconnect")
THUMBNAIL_EVENTS = ("departure warning", "lane change", "lane lost")
MAX_EVENT_ROWS = 300


def report_path(telemetry: Path) -> Path:
    """Where a video's page goes by default: `NAME.report.html` beside `NAME.jsonl`."""
    return telemetry.with_name(telemetry.stem + REPORT_SUFFIX)


def annotated_video(telemetry: Path) -> Path | None:
    """The annotated MP4 that `batch` writes beside a telemetry file, if it is there."""
    video = telemetry.with_name(f"{telemetry.stem}_lanes.mp4")
    return video if video.is_file() else None


def source_kind(source: str) -> str:
    return source if source in ("predicted", "none") else "measured"


def _values(records: Sequence[dict[str, Any]], name: str, scale: float = 1.0) -> np.ndarray:
    return np.array([np.nan if r.get(name) is None else r[name] * scale for r in records], float)


def _has(event: str, kinds: Sequence[str]) -> bool:
    return any(kind in event for kind in kinds)


def headline(records: Sequence[dict[str, Any]]) -> list[tuple[str, str]]:
    """The page's figures: frames, duration, share by source, |offset| p95, median width, counts
    of departure warnings, lane changes and lost lanes."""
    kinds = [source_kind(r["source"]) for r in records]
    offsets = np.abs(_values(records, "offset_m"))
    widths = _values(records, "lane_width_m")
    events = [event for r in records for event in r.get("events") or ()]
    times = [r["time_s"] for r in records if r.get("time_s") is not None]

    def share(kind: str) -> str:
        return f"{100 * kinds.count(kind) / len(kinds):.1f} %"

    def count(kind: str) -> str:
        return str(sum(kind in event for event in events))

    known = offsets[np.isfinite(offsets)]
    width = widths[np.isfinite(widths)]
    return [
        ("frames", str(len(records))),
        ("duration", f"{times[-1] - times[0]:.1f} s" if len(times) > 1 else "–"),
        ("measured", share("measured")), ("predicted", share("predicted")), ("no lane", share("none")),
        ("|offset| p95", f"{np.percentile(known, 95):.2f} m" if len(known) else "–"),
        ("lane width (median)", f"{np.median(width):.2f} m" if len(width) else "–"),
        ("departure warnings", count("departure warning")), ("lane changes", count("lane change")),
        ("lanes lost", count("lane lost")),
    ]


def _times_s(records: Sequence[dict[str, Any]]) -> np.ndarray:
    """Frame times; a record without one (ground truth of another tool) counts frames instead."""
    if all(r.get("time_s") is not None for r in records):
        return np.array([r["time_s"] for r in records], float)
    return np.array([r["frame"] for r in records], float)


def render(records: Sequence[dict[str, Any]], *, title: str, video: Path | None = None,
           threads: int | None = None) -> str:
    """The page of one video's telemetry (with thumbnails from `video`, its annotated MP4)."""
    # matplotlib loads only here: a batch imports this module, and most of its commands draw no plot
    from lanetrack.outputs.report.plots import Series, timeline_svg

    if not records:
        raise ValueError(f"{title}: the telemetry has no records")
    times_s = _times_s(records)
    series = [Series("offset (m)", _values(records, "offset_m")),
              Series("lane width (m)", _values(records, "lane_width_m")),
              Series("curvature (1/km)", _values(records, "curvature_1pm", 1000.0)),
              Series("confidence", _values(records, "confidence"), (0.0, 1.05))]
    notable = [(position, event) for position, r in enumerate(records) for event in r.get("events") or ()
               if _has(event, NOTABLE_EVENTS)]
    lane_changes_s = [float(times_s[p]) for p, event in notable if "lane change" in event]
    plot = timeline_svg(times_s, series, [source_kind(r["source"]) for r in records],
                        [r.get("departure") for r in records], lane_changes_s)
    body = [figures_list(headline(records)), "<h2>Over time</h2>", plot]
    if video is not None:
        chosen = spread([p for p, event in notable if _has(event, THUMBNAIL_EVENTS)])
        images = thumbnails(video, chosen, threads=threads)
        if images:
            captions = {p: "; ".join(e for q, e in notable if q == p and _has(e, THUMBNAIL_EVENTS)) for p in images}
            body += [f"<h2>Frames at the events ({escape(video.name)})</h2>", '<div class="thumbs">']
            body += [f'<figure><img src="{uri}" alt="frame {records[p]["frame"]}"><figcaption>'
                     f'{times_s[p]:.2f} s, frame {records[p]["frame"]}: {escape(captions[p])}</figcaption></figure>'
                     for p, uri in sorted(images.items())]
            body.append("</div>")
    body.append(f"<h2>Events ({len(notable)})</h2>")
    if notable:
        columns = [Column("time (s)", numeric=True), Column("frame", numeric=True), Column("event")]
        rows = [[Cell(f"{times_s[p]:.2f}", float(times_s[p])), Cell(str(records[p]["frame"]), records[p]["frame"]),
                 Cell(event, event)] for p, event in notable[:MAX_EVENT_ROWS]]
        body.append(table(columns, rows))
        if len(notable) > MAX_EVENT_ROWS:
            body.append(f"<p>… and {len(notable) - MAX_EVENT_ROWS} more (all are in the telemetry)</p>")
    else:
        body.append("<p>No departure warning, lane change or lost lane.</p>")
    subtitle = f"lanetrack report, {counted(len(records), 'frame')}" + (f", video {video.name}" if video else ", no annotated video")
    return document(title, subtitle, "".join(body))


def write_video_report(telemetry: Path, output: Path | None = None, *, video: Path | None = None,
                       title: str | None = None, overwrite: bool = True, threads: int | None = None) -> Path:
    """Read `telemetry`, write its page to `output` (default `report_path`); the MP4 for the
    thumbnails is `video`, else the one `annotated_video` finds."""
    records = read_telemetry(telemetry)
    page = render(records, title=title or telemetry.stem, video=video or annotated_video(telemetry), threads=threads)
    return write_page(output or report_path(telemetry), page, overwrite=overwrite)
