"""One video of a batch: where its outputs go, the task a worker runs for it, and its summary.

Per video, in OUTDIR/<relative folder>/ (the relative path from lanetrack.batch.inputs):
`<stem>_lanes.mp4` (unless the video is not wanted), `<stem>.jsonl` (telemetry),
`<stem>.report.html` (its page) and `<stem>.summary.json`. Each output takes its name only
when complete, and the summary JSON is written last: a video is finished when its summary says
`done` for the same input file and settings and the outputs it lists exist. `run_task` is the one function a worker runs for a
video (a `BatchJob`: the `VideoJob` of the video and where its summary goes), on the local pool
and on Ray alike; it never raises for a bad video: the failure is a `failed` summary with a
one-line reason."""

from __future__ import annotations

import hashlib
import json
import math
import os
import time
from collections import Counter
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from lanetrack.batch.inputs import VideoInput
from lanetrack.config import LanetrackConfig
from lanetrack.engine.loop import RunSummary
from lanetrack.engine.runner import tree_cpu_s
from lanetrack.engine.session import Session, VideoJob
from lanetrack.frame import FrameRecord, FrameResult
from lanetrack.io.files import partial_path, write_text_output
from lanetrack.io.video import VideoInfo
from lanetrack.outputs.report.video import write_video_report
from lanetrack.outputs.sinks import Progress, Sink
from lanetrack.setup.camera_setup import fit_warnings
from lanetrack.sources.files import video_frames

PROGRESS_INTERVAL_S = 0.25  # how often a task reports the frames it has done
# how long a stopped video may take to finish its partial outputs (x264 flushes its queue),
# on the local pool and on Ray alike
STOP_TIMEOUT_S = 30.0
# a worker runs one video on one core: OpenCV's thread pool and the video's ffmpeg decoder each
# get this many threads (by default each takes every core, and N workers would not mean N cores)
WORKER_THREADS = 1

ProgressReport = Callable[[int], None]  # called with the frames done since the last call


@dataclass(frozen=True, kw_only=True)
class BatchJob(VideoJob):
    """What a worker needs to process one video of a batch and where it writes (all paths
    absolute): its `VideoJob` (the annotated MP4 `video` None when only the numbers are wanted;
    the outputs are replaced), its name and its summary."""

    name: str  # the relative path, as shown and in the summary
    telemetry: Path
    summary: Path
    overwrite: bool = True

    @property
    def fingerprint(self) -> str:
        """Identifies the input file's version and the settings: outputs made with another
        fingerprint are stale."""
        stat = Path(self.input).stat()
        key = json.dumps([self.config.model_dump(mode="json"), self.frames, stat.st_size, stat.st_mtime_ns])
        return hashlib.sha256(key.encode()).hexdigest()[:16]


def plan_jobs(videos: Iterable[VideoInput], outdir: Path | str, config: LanetrackConfig, *,
              video: bool = True, frames: int | None = None) -> list[BatchJob]:
    outdir = Path(os.path.abspath(outdir))
    jobs = []
    for item in videos:
        stem = outdir / item.relative.parent / item.relative.stem
        jobs.append(BatchJob(
            input=item.path, name=item.relative.as_posix(),
            video=stem.with_name(f"{stem.name}_lanes.mp4") if video else None,
            telemetry=stem.with_name(f"{stem.name}.jsonl"), summary=stem.with_name(f"{stem.name}.summary.json"),
            config=config, frames=frames,
        ))
    return jobs


def finished_summary(job: BatchJob) -> dict[str, Any] | None:
    """The summary of an earlier complete run of `job` (same input and settings, every output
    it needs present), or None when the video has to be (re)done."""
    try:
        summary = json.loads(job.summary.read_text(encoding="utf-8"))
        fingerprint = job.fingerprint
    except (OSError, ValueError):
        return None
    if not isinstance(summary, dict) or summary.get("status") != "done" or summary.get("fingerprint") != fingerprint:
        return None
    wanted = [job.telemetry] + ([job.video] if job.video is not None else [])
    return summary if all(path.is_file() for path in wanted) else None


def event_kind(event: str) -> str:
    """An event's kind without its side and details: 'left measurement rejected: far from
    prediction (d2=31)' -> 'measurement rejected'."""
    head = event.split(":", 1)[0].strip()
    for side in ("left ", "right "):
        if head.startswith(side):
            return head[len(side):]
    return head


def _rounded(value: float | None, decimals: int) -> float | None:
    return None if value is None or not math.isfinite(value) else round(float(value), decimals)


class VideoStats(Sink):
    """A sink that folds one video's telemetry into its summary figures (the counts of frames
    by the source of their estimate come with the run's `RunSummary`)."""

    def __init__(self) -> None:
        self.events: Counter[str] = Counter()
        self._offsets: list[float] = []
        self._widths: list[float] = []
        self._curvatures: list[float] = []

    def open(self) -> None:
        pass

    def write(self, result: FrameResult) -> None:
        self.add(result.record)

    def close(self, failure: type[BaseException] | None = None) -> None:
        pass

    def add(self, record: FrameRecord) -> None:
        self.events.update(event_kind(event) for event in record.events)
        for values, value in ((self._offsets, record.offset_m), (self._widths, record.lane_width_m),
                              (self._curvatures, record.curvature_1pm)):
            if value is not None:
                values.append(value)

    def figures(self) -> dict[str, Any]:
        offsets = np.abs(self._offsets) if self._offsets else None
        return {
            "offset_abs_mean_m": _rounded(float(offsets.mean()), 4) if offsets is not None else None,
            "offset_abs_p95_m": _rounded(float(np.percentile(offsets, 95)), 4) if offsets is not None else None,
            "lane_width_median_m": _rounded(float(np.median(self._widths)), 4) if self._widths else None,
            "curvature_min_1pm": _rounded(min(self._curvatures), 8) if self._curvatures else None,
            "curvature_max_1pm": _rounded(max(self._curvatures), 8) if self._curvatures else None,
            "events_total": sum(self.events.values()),
            "events": dict(sorted(self.events.items())),
        }


def _track(job: BatchJob, sinks: list[Sink]) -> tuple[RunSummary, VideoInfo, str | None]:
    """The library's run loop over the video, one frame at a time, into its outputs and `sinks`:
    the run's summary, the video's size and rate, and the decoder's report of lost frames or errors."""
    info, source = video_frames(job.input, limit=job.frames, decoder_threads=WORKER_THREADS)
    session = Session(job.config, info, source=source)
    session.add(job.telemetry_sink(), job.video_sink(info), *sinks)
    summary = session.run()
    return summary, info, source.loss_report()


def one_line(error: BaseException) -> str:
    """The reason of a failure on one line; errors not written for users also get their type."""
    text = " ".join(str(error).split())
    if isinstance(error, OSError | ValueError | RuntimeError) and text:
        return text
    return f"{type(error).__name__}: {text}" if text else type(error).__name__


def run_task(job: BatchJob, progress: ProgressReport | None = None) -> dict[str, Any]:
    """Process one video into its outputs and return its summary (also written as
    `job.summary`, last). A bad video returns a `failed` summary with the reason; a
    KeyboardInterrupt (the batch stopping) propagates, leaving partial outputs `.partial`."""
    started, started_at, cpu_started = time.perf_counter(), time.time(), tree_cpu_s()
    stats, reporter = VideoStats(), Progress(progress, interval_s=PROGRESS_INTERVAL_S)
    summary: dict[str, Any] = {**_names(job), "status": "done", "error": None,
                               "warning": None, "fit_warnings": None, "frames": None, "measured_frames": None,
                               "predicted_frames": None, "none_frames": None}
    fingerprint = None
    try:
        fingerprint = job.fingerprint  # of the file as it is read (it may change while the batch runs)
        ran, info, summary["warning"] = _track(job, [stats, reporter])
        # why the preset may not fit this video (what `process` warns of), each with the way out
        summary["fit_warnings"] = fit_warnings(job.config, info.size, ran.frames, ran.measured, job.input) or None
        write_video_report(job.telemetry, video=job.video, title=job.name, threads=WORKER_THREADS)  # NAME.report.html
    except Exception as error:  # noqa: BLE001 - any failure of one video is that video's row, not the batch's
        summary.update(status="failed", error=one_line(error), output=None, telemetry=None)  # none kept
        ran = None
    reporter.flush()
    wall_s = time.perf_counter() - started
    if ran is not None:
        summary.update(frames=ran.frames, measured_frames=ran.measured, predicted_frames=ran.predicted,
                       none_frames=ran.none)
    summary.update(stats.figures())
    cpu_s = tree_cpu_s() - cpu_started  # the worker's threads and the video's ffmpeg decoder and encoder
    summary.update(
        duration_s=round(ran.frames / info.fps, 3) if ran is not None else None,
        fps=round(ran.fps, 1) if ran is not None else None,
        wall_s=round(wall_s, 3), cpu_s=round(cpu_s, 3),
        cpu_ms_per_frame=round(1e3 * cpu_s / ran.frames, 2) if ran is not None and ran.frames else None,
        # cores kept busy per video played in real time: what a fleet's hours of video cost
        core_hours_per_video_hour=round(cpu_s * info.fps / ran.frames, 3) if ran is not None and ran.frames else None,
        started_at=round(started_at, 3), finished_at=round(time.time(), 3),
        preset=job.config.name, fingerprint=fingerprint,
        outputs={"video": str(job.video) if job.video is not None else None, "telemetry": str(job.telemetry)},
    )
    if summary["status"] == "done":
        for path in (job.video, job.telemetry):  # an earlier interrupted run's leftovers
            if path is not None:
                partial_path(path).unlink(missing_ok=True)
    else:
        for path in (job.video, job.telemetry):  # a failed video keeps no outputs under final names
            if path is not None:
                path.unlink(missing_ok=True)
    write_text_output(job.summary, json.dumps(summary, indent=1) + "\n", overwrite=True)
    return summary


@dataclass(frozen=True)
class FramesDone:
    """Progress of a runner: this many more frames of the batch are done."""

    count: int


@dataclass(frozen=True)
class VideoDone:
    """A runner finished job `index` (done or failed) with this summary."""

    index: int
    summary: dict[str, Any]


RunnerEvent = FramesDone | VideoDone


def failed_summary(job: BatchJob, reason: str) -> dict[str, Any]:
    """The row of a video whose task did not return (its worker died)."""
    return {**_names(job), "status": "failed", "error": reason, "preset": job.config.name}


def _names(job: BatchJob) -> dict[str, str | None]:
    """A row's first columns: the input, its relative `name`, and the files written for it (the
    annotated MP4 `output`, None without one, and the `telemetry`)."""
    return {"input": str(job.input), "name": job.name, "output": None if job.video is None else str(job.video),
            "telemetry": str(job.telemetry)}


def one_core() -> None:
    """Keep this worker process on one core: OpenCV's own thread pool otherwise spreads each call
    over every core (the decoder's threads are set where it starts, in `run_task`)."""
    import cv2

    cv2.setNumThreads(WORKER_THREADS)
