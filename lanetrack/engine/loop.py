"""The run loop: frames from a source, through a pipeline, into sinks.

    source (Frames) -> Pipeline or ParallelRunner (FrameResults) -> [annotator] -> sinks

Per frame, in order: the pipeline's result; the loop's pace (frames per second through it, what
the HUD shows) and the frames the source dropped (the gaps in its indices: a live source skips
the frames the pipeline had no time for); the drawing the sinks need (`Sink.needs`), drawn once
by the annotator and timed as the "overlay" stage; the latency, from the frame's arrival at the
source to here; then the finished result, built once, goes to each sink's `write` (a stop signal
waits until the last one has the frame). `lanetrack.engine.session` wires the pieces for a run.
"""

from __future__ import annotations

import time
from collections.abc import Iterable, Iterator, Sequence
from contextlib import ExitStack
from dataclasses import dataclass, replace
from typing import Protocol

import numpy as np

from lanetrack.frame import Frame, FrameResult
from lanetrack.io.signals import finalizing
from lanetrack.outputs.annotator import LaneAnnotator
from lanetrack.outputs.sinks import ANNOTATED, Drawing, Sink, drawing_needed
from lanetrack.text import counted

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
    confident: int = 0  # frames whose lane was at least tracking.min_confidence sure
    lane_changes: int = 0

    @property
    def fps(self) -> float:
        return self.frames / max(self.elapsed_s, 1e-9)

    @property
    def work_ms_per_frame(self) -> float:
        return self.work_ms / max(self.frames, 1)

    def describe(self) -> str:
        """The one-line summary the commands print."""
        return (f"{counted(self.frames, 'frame')}, lanes found on {self.detected}"
                f" ({100 * self.detected / max(self.frames, 1):.1f}%), {self.fps:.1f} FPS end-to-end,"
                f" {self.work_ms_per_frame:.1f} ms of pipeline work a frame"
                f" (lane measured on {self.measured}, predicted on {self.predicted}, none on {self.none};"
                f" confident on {self.confident});"
                f" {counted(self.departure_warnings, 'departure warning')}, {counted(self.lane_changes, 'lane change')}")

    def describe_realtime(self) -> str:
        """The line a real-time run prints first: what was dropped, and the latency."""
        line = f"{counted(self.frames, 'frame')} processed, {self.dropped} dropped"
        if self.latency_ms is not None:
            line += ", latency p50 {:.1f} ms, p95 {:.1f} ms, max {:.1f} ms".format(*self.latency_ms)
        return line


def latency_summary(latencies_ms: Sequence[float]) -> tuple[float, float, float] | None:
    """Median, 95th percentile and maximum (None for no frames)."""
    if not latencies_ms:
        return None
    p50, p95 = np.percentile(latencies_ms, [50, 95])
    return float(p50), float(p95), float(max(latencies_ms))


def results(source: Iterable[Frame], stages: Stages, annotator: LaneAnnotator | None = None, *,
            needs: frozenset[Drawing] = ANNOTATED) -> Iterator[FrameResult]:
    """The results of `source`, in order, with the loop's pace, the frames dropped so far (an
    event on the frame after each gap), the drawing `needs` asks for when an annotator is given
    ("annotated": the drawn frame, with the mini-map inset when the overlay shows it; "minimap":
    the bird's-eye view, drawn for "annotated" too when the overlay shows it), and the latency
    from the frame's arrival to its hand-over."""
    annotate = annotator is not None and "annotated" in needs
    draw_minimap = annotator is not None and ("minimap" in needs or annotate and annotator.config.minimap)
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
        view = annotator.draw_minimap(result) if draw_minimap and annotator is not None else None
        annotated = None
        if annotate and annotator is not None:
            annotated = annotator.annotate(result.frame, result, inset=view, pace=(fps, dropped))
        handed_s = time.perf_counter()
        yield replace(result, fps=fps, dropped=dropped, events=events, annotated=annotated, minimap=view,
                      latency_ms=(handed_s - result.arrival_s) * 1e3,
                      timings_ms={**result.timings_ms, "overlay": (handed_s - now) * 1e3})


def run(source: Iterable[Frame], stages: Stages, sinks: Sequence[Sink], *,
        annotator: LaneAnnotator | None = None) -> RunSummary:
    """Open the sinks, write every result of `source` to each, close them (each told how the run
    ended, so an interrupted run keeps what it wrote) and close the source when it can be. The
    annotator draws what the sinks need (none: no drawing). A live source that is lost ends its
    frames normally, so every sink is finished; the summary says why (`lost`)."""
    needs = drawing_needed(sinks)
    if needs and annotator is None:
        raise ValueError(f"the sinks show the drawing ({', '.join(sorted(needs))}): run the loop with an annotator")
    counts = {"sliding_window": 0, "look_ahead": 0, "hough": 0, "predicted": 0, "none": 0}
    frames = detected = confident = dropped = warnings = lane_changes = 0
    work_ms = 0.0
    latencies_ms: list[float] = []
    started = time.perf_counter()
    with ExitStack() as stack:
        if (close_source := getattr(source, "close", None)) is not None:
            stack.callback(close_source)
        for sink in sinks:
            stack.enter_context(sink)
        for result in results(source, stages, annotator, needs=needs):
            with finalizing():  # each frame reaches every sink or none: a stop waits for the last
                for sink in sinks:
                    sink.write(result)
            frames += 1
            detected += result.lane.detected
            confident += result.lane.detected and result.lane.confident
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
                      departure_warnings=warnings, lane_changes=lane_changes, confident=confident)
