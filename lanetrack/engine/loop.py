"""The run loop every command uses: frames from a source, through a pipeline, into sinks.

    source (Frames) -> Pipeline or ParallelRunner (FrameResults) -> [annotator] -> sinks

Per frame, in order: the pipeline's result; the loop's pace (frames per second through it, what
the HUD shows) and the frames the source dropped (the gaps in its indices: a live source skips
the frames the pipeline had no time for); the drawing, when an annotator is given (timed as the
"overlay" stage, once for every sink that shows it); the latency, from the frame's arrival at
the source to here; then each sink's `write` (a stop signal waits until the last one has the frame).
"""

from __future__ import annotations

import time
from collections.abc import Iterable, Iterator, Sequence
from contextlib import ExitStack, closing
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Protocol

import numpy as np

from lanetrack.config import LanetrackConfig, load_config
from lanetrack.engine.pipeline import Pipeline, warm_up
from lanetrack.engine.runner import ParallelRunner
from lanetrack.frame import Frame, FrameResult
from lanetrack.io.signals import finalizing
from lanetrack.io.video import VideoInfo
from lanetrack.outputs.annotator import LaneAnnotator
from lanetrack.outputs.sinks import Sink
from lanetrack.sources.ffmpeg_input import SourceOptions, StreamError, is_realtime
from lanetrack.sources.live import EventHandler, Frames, open_source

FPS_SMOOTHING = 0.1  # weight of the newest frame in the pace


class Stages(Protocol):
    """What turns frames into results in order: a `Pipeline`, or a `ParallelRunner` around one."""

    def results(self, frames: Iterable[Frame]) -> Iterator[FrameResult]: ...


@dataclass(frozen=True)
class RunSummary:
    """What a run did: frames by the source of their lane estimate, wall time (until the last
    frame was written to every sink), and the pipeline's own milliseconds."""

    frames: int
    detected: int  # both boundaries reported (measured or predicted)
    measured: int  # a measurement was used (sliding_window, look_ahead or hough)
    predicted: int  # the tracker's prediction only
    none: int  # no lane
    elapsed_s: float
    work_ms: float  # summed stage times of all frames
    dropped: int = 0  # frames the source skipped (the gaps in the frame indices)
    latency_ms: tuple[float, float, float] | None = None  # median, 95th percentile and maximum
    lost: str | None = None  # why a live source ended in an error (`LiveSource.lost`)
    departure_warnings: int = 0  # warnings started (`departure warning` events)
    lane_changes: int = 0

    @property
    def fps(self) -> float:
        return self.frames / max(self.elapsed_s, 1e-9)

    @property
    def work_ms_per_frame(self) -> float:
        return self.work_ms / max(self.frames, 1)

    def describe(self) -> str:
        """The one-line summary the commands print."""
        return (f"{self.frames} frames, lanes found on {self.detected}"
                f" ({100 * self.detected / max(self.frames, 1):.1f}%), {self.fps:.1f} FPS end-to-end,"
                f" {self.work_ms_per_frame:.1f} ms of pipeline work a frame"
                f" (lane measured on {self.measured}, predicted on {self.predicted}, none on {self.none});"
                f" {self.departure_warnings} departure warnings, {self.lane_changes} lane changes")

    def describe_realtime(self) -> str:
        """The line a real-time run prints first: what was dropped, and the latency."""
        line = f"{self.frames} frames processed, {self.dropped} dropped"
        if self.latency_ms is not None:
            line += ", latency p50 {:.1f} ms, p95 {:.1f} ms, max {:.1f} ms".format(*self.latency_ms)
        return line


def latency_summary(latencies_ms: Sequence[float]) -> tuple[float, float, float] | None:
    """Median, 95th percentile and maximum (None for no frames)."""
    if not latencies_ms:
        return None
    p50, p95 = np.percentile(latencies_ms, [50, 95])
    return float(p50), float(p95), float(max(latencies_ms))


def open_input(spec: str, config: LanetrackConfig, options: SourceOptions | None = None, *,
               limit: int | None = None, on_event: EventHandler | None = None) -> tuple[VideoInfo, Frames]:
    """`open_source` for a run of `config`'s pipeline. A real-time source's frames start to arrive
    as it opens, so the pipeline's one-time costs are paid before (`warm_up`), not by its first
    frames while the others wait."""
    if is_realtime(spec, options or SourceOptions()):
        warm_up(config)
    return open_source(spec, options, limit=limit, on_event=on_event)


def results(source: Iterable[Frame], stages: Stages, annotator: LaneAnnotator | None = None) -> Iterator[FrameResult]:
    """The results of `source`, in order, with the loop's pace, the frames dropped so far (an
    event on the frame after each gap), given an annotator drawn (`annotated`, and `minimap`
    when the overlay shows it), and the latency from the frame's arrival to its hand-over."""
    fps = previous = None
    dropped = expected = 0
    for result in stages.results(source):
        now = time.perf_counter()
        if previous is not None:
            rate = 1.0 / max(now - previous, 1e-6)
            fps = rate if fps is None else (1 - FPS_SMOOTHING) * fps + FPS_SMOOTHING * rate
        previous = now
        events = result.events
        if (gap := result.index - expected) > 0:
            dropped += gap
            events = (*events, f"{gap} frame{'s' * (gap > 1)} dropped")
        expected = result.index + 1
        result = replace(result, fps=fps, dropped=dropped, events=events)  # what the HUD shows
        annotated = view = None
        if annotator is not None:
            view = annotator.draw_minimap(result) if annotator.config.minimap else None
            annotated = annotator.annotate(result.frame, result, inset=view)
        handed_s = time.perf_counter()
        result.timings_ms["overlay"] = (handed_s - now) * 1e3
        yield replace(result, annotated=annotated, minimap=view, latency_ms=(handed_s - result.arrival_s) * 1e3)


def run(source: Iterable[Frame], stages: Stages, sinks: Sequence[Sink], *,
        annotator: LaneAnnotator | None = None) -> RunSummary:
    """Open the sinks, write every result of `source` to each, close them (each told how the run
    ended, so an interrupted run keeps what it wrote) and close the source when it can be. A live
    source that is lost ends its frames normally, so every sink is finished; the summary says
    why (`lost`)."""
    counts = {"sliding_window": 0, "look_ahead": 0, "hough": 0, "predicted": 0, "none": 0}
    frames = detected = dropped = warnings = lane_changes = 0
    work_ms = 0.0
    latencies_ms: list[float] = []
    started = time.perf_counter()
    with ExitStack() as stack:
        if (close_source := getattr(source, "close", None)) is not None:
            stack.callback(close_source)
        for sink in sinks:
            stack.enter_context(sink)
        for result in results(source, stages, annotator):
            with finalizing():  # each frame reaches every sink or none: a stop waits for the last
                for sink in sinks:
                    sink.write(result)
            frames += 1
            detected += result.lane.detected
            counts[result.lane.source] += 1
            warnings += sum(event.startswith("departure warning") for event in result.lane.events)
            lane_changes += sum(event.startswith("lane change") for event in result.lane.events)
            work_ms += sum(result.timings_ms.values())
            dropped = result.dropped
            if result.latency_ms is not None:
                latencies_ms.append(result.latency_ms)
        elapsed_s = time.perf_counter() - started
    measured = counts["sliding_window"] + counts["look_ahead"] + counts["hough"]
    return RunSummary(frames=frames, detected=detected, measured=measured,
                      predicted=counts["predicted"], none=counts["none"], elapsed_s=elapsed_s, work_ms=work_ms,
                      dropped=dropped, latency_ms=latency_summary(latencies_ms), lost=getattr(source, "lost", None),
                      departure_warnings=warnings, lane_changes=lane_changes)


def track(video: Path | str, config: LanetrackConfig | Path | str | None = None, *, frames: int | None = None,
          annotate: bool = False, threads: int | None = 1,
          source_options: SourceOptions | None = None) -> Iterator[FrameResult]:
    """The results of a video from its first frame (at most `frames`), with a fresh pipeline:
    `video` is a file, a stream URL, a camera (`/dev/video0`) or `-` (stdin), read as
    `source_options` say (`lanetrack.sources.live`; a live source in real time by default).
    `config` is a config, a preset file, or None for the default preset. With `annotate`, each
    result carries its drawn frame (`annotated`). `threads` other than 1 runs the pipeline on
    that many cores (None: the usable cores; `lanetrack.engine.runner`). A live source lost for good
    raises `StreamError` after its last result."""
    if not isinstance(config, LanetrackConfig):
        config = load_config(config)
    info, source = open_input(str(video), config, source_options, limit=frames)
    with closing(source):
        pipeline = Pipeline(config, info)
        annotator = LaneAnnotator(config, pipeline.birdseye) if annotate else None
        if threads == 1:
            yield from results(source, pipeline, annotator)
        else:
            with ParallelRunner(pipeline, threads) as runner:
                yield from results(source, runner, annotator)
    if lost := getattr(source, "lost", None):
        raise StreamError(lost)
