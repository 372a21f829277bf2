"""The batch's outputs beside summary.csv that span its videos: `telemetry.parquet` (every
video's telemetry in one Parquet file, its `video` column the video's path under OUTDIR without
the extension, e.g. `car1/front`) and `report.html` (the batch's page, linking each video's
`NAME.report.html`, which the video's task writes).

Failed videos have no telemetry; skipped ones (complete from an earlier run) keep theirs, so
both files always cover every video with telemetry in OUTDIR's batch.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from lanetrack.outputs.report.batch import telemetry_of, video_name, write_batch_report
from lanetrack.outputs.telemetry_files import read_telemetry

BATCH_TELEMETRY = "telemetry.parquet"


def write_batch_outputs(outdir: Path, rows: Sequence[dict[str, Any]], batch: dict[str, Any]) -> list[Path]:
    """Write OUTDIR's telemetry dataset (when any video has telemetry) and its report; the files written."""
    from lanetrack.outputs.parquet import write_batch_dataset  # pyarrow only when a batch ends

    absolute = Path(os.path.abspath(outdir))  # the rows' telemetry paths are absolute
    videos = [(video_name(row, absolute), telemetry) for row in rows
              if row["status"] != "failed" and (telemetry := telemetry_of(row)) is not None and telemetry.is_file()]
    records = ((name, read_telemetry(telemetry)) for name, telemetry in videos)  # one video at a time
    dataset = write_batch_dataset(outdir / BATCH_TELEMETRY, records) if videos else None
    return [*([dataset] if dataset is not None else []), write_batch_report(outdir, rows, batch)]
