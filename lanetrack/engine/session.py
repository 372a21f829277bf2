"""One place wires a run: `Session` makes the pipeline, the stages that run it (the pipeline
itself, or a `ParallelRunner` around it), the annotator (only when something draws) and holds
the sinks; `VideoJob` is one video's run as a plan (input, config, output files); `track` is the
library's one-call run.

Every command runs through a session (`process`, `live`, `bench`, each video of `batch`), so
the pieces are put together the same way everywhere: the drawing a run does is what its sinks
need (`lanetrack.outputs.sinks.Sink.needs`), with the pipeline's geometry and its detector's
mask; a session that opened its source closes it.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Self

from lanetrack.config import LanetrackConfig, load_config
from lanetrack.engine.detectors import warm_up
from lanetrack.engine.loop import RunSummary, Stages, results, run
from lanetrack.engine.pipeline import Pipeline
from lanetrack.engine.runner import ParallelRunner
from lanetrack.engine.workers import SharedFrames, WorkerUsage
from lanetrack.frame import Frame, FrameResult
from lanetrack.io.video import VideoInfo
from lanetrack.outputs.annotator import LaneAnnotator
from lanetrack.outputs.sinks import (
    ANNOTATED,
    NOTHING,
    AnnotatedVideoSink,
    Drawing,
    Sink,
    TelemetrySink,
    drawing_needed,
)
from lanetrack.sources.ffmpeg_input import SourceOptions, StreamError, is_realtime, resolve_stdin
from lanetrack.sources.live import EventHandler, Frames, open_source


def open_input(spec: str, config: LanetrackConfig, options: SourceOptions | None = None, *,
               limit: int | None = None, on_event: EventHandler | None = None) -> tuple[VideoInfo, Frames]:
    """`open_source` for a run of `config`'s pipeline. A real-time source's frames start to arrive
    as it opens, so the detector's one-time costs are paid before (`warm_up`), not by its first
    frames while the others wait. `-` redirected from a file is that file (`resolve_stdin`)."""
    spec = resolve_stdin(spec)
    if is_realtime(spec, options or SourceOptions()):
        warm_up(config)
    return open_source(spec, options, limit=limit, on_event=on_event)


class Session:
    """The wiring of one run of `config` on a video of `info`: `pipeline`, `stages` (a
    `ParallelRunner` on `threads` cores when `threads` is not 1, or when `runner` asks for its
    process-wide settings on one core; `shared`: a block the frames may come from), `annotator`
    (made on first use) and `sinks` (`add`). It owns `source` when given one: it closes it when
    the session ends (and when the session cannot be made).

    `run` sends the frames through to the sinks; `results` yields them, drawn as asked, for a
    caller that consumes them itself (inside the session's `with` block, which starts and stops
    the runner's workers once for every call).
    """

    def __init__(self, config: LanetrackConfig, info: VideoInfo, *, source: Frames | None = None,
                 threads: int | None = 1, runner: bool = False, shared: SharedFrames | None = None) -> None:
        self.config, self.info, self.source = config, info, source
        try:
            self.pipeline = Pipeline(config, info)
        except BaseException:
            self.close()
            raise
        self.runner = ParallelRunner(self.pipeline, threads, shared=shared) if runner or threads != 1 else None
        self.stages: Stages = self.runner or self.pipeline
        self.sinks: list[Sink] = []

    @classmethod
    def open(cls, spec: str | Path, config: LanetrackConfig, options: SourceOptions | None = None, *,
             limit: int | None = None, on_event: EventHandler | None = None, threads: int | None = 1,
             runner: bool = False) -> Self:
        """A session on the input `spec` (a file, stream, camera or `-`, read as `options` say;
        at most `limit` frames, its events to `on_event`), which it owns."""
        info, source = open_input(str(spec), config, options, limit=limit, on_event=on_event)
        return cls(config, info, source=source, threads=threads, runner=runner)

    @cached_property
    def annotator(self) -> LaneAnnotator:
        return LaneAnnotator(self.config, self.pipeline.birdseye, canvas_mask=self.pipeline.detector.canvas_mask)

    @property
    def threads(self) -> int:
        """The cores the stages run on."""
        return 1 if self.runner is None else self.runner.threads

    def worker_usage(self) -> list[WorkerUsage]:
        """CPU and memory of the runner's prepare workers (none outside the `with` block)."""
        return [] if self.runner is None else self.runner.worker_usage()

    @property
    def lost(self) -> str | None:
        """Why a live source ended in an error (`LiveSource.lost`), or None."""
        return getattr(self.source, "lost", None)

    def loss_report(self) -> str | None:
        """What the source lost, if anything (after the last frame)."""
        return None if self.source is None else self.source.loss_report()

    def add(self, *sinks: Sink | None) -> None:
        """Append the sinks given (None: not wanted). They are written in this order and closed
        in the reverse one (the first added last)."""
        self.sinks += [sink for sink in sinks if sink is not None]

    def files(self) -> list[Path]:
        """The files the sinks wrote (or kept after an interruption), the last added first."""
        return [path for sink in reversed(self.sinks) if (path := getattr(sink, "final_path", None)) is not None]

    def reset(self) -> None:
        """Start the video again: the detector's and the annotator's state."""
        self.pipeline.reset()
        self.annotator.reset()

    def __enter__(self) -> Self:
        if self.runner is not None:
            try:
                self.runner.__enter__()
            except BaseException:
                self.close()
                raise
        return self

    def __exit__(self, *exc_info: object) -> None:
        try:
            if self.runner is not None:
                self.runner.__exit__(*exc_info)
        finally:
            self.close()

    def close(self) -> None:
        """Close the source the session owns (safe to call twice)."""
        if self.source is not None:
            self.source.close()

    def results(self, frames: Iterable[Frame] | None = None, *,
                needs: frozenset[Drawing] = NOTHING) -> Iterator[FrameResult]:
        """The results of `frames` (default: the session's source), with the drawing `needs`
        asks for (`lanetrack.engine.loop.results`), inside the session's `with` block."""
        annotator = self.annotator if needs else None
        return results(self._frames(frames), self.stages, annotator, needs=needs)

    def run(self, frames: Iterable[Frame] | None = None) -> RunSummary:
        """Run `frames` (default: the session's source) into the sinks (`lanetrack.engine.loop.run`),
        the annotator drawing what they need; the session ends with it."""
        with self:
            annotator = self.annotator if drawing_needed(self.sinks) else None
            return run(self._frames(frames), self.stages, self.sinks, annotator=annotator)

    @property
    def frames(self) -> Frames:
        """The session's source (a session made without one runs the frames it is given)."""
        if self.source is None:
            raise ValueError("this session has no source: give it the frames to run")
        return self.source

    def _frames(self, frames: Iterable[Frame] | None) -> Iterable[Frame]:
        return self.frames if frames is None else frames


@dataclass(frozen=True)
class VideoJob:
    """One video's run as a plan: its input, its config, the files it writes (the annotated MP4
    `video`, the `telemetry`; None: not written) and at most how many `frames`. Its sinks claim
    their targets when made (`video_sink`, `telemetry_sink`), so a refused output fails before
    any work."""

    input: Path
    config: LanetrackConfig
    video: Path | None = None
    telemetry: Path | None = None
    frames: int | None = None  # only the first N frames
    overwrite: bool = False

    def open(self, *, threads: int | None = 1, runner: bool = False, source_options: SourceOptions | None = None,
             on_event: EventHandler | None = None) -> Session:
        """A session on the job's input (read as `source_options` say), no sink added yet."""
        return Session.open(self.input, self.config, source_options, limit=self.frames, on_event=on_event,
                            threads=threads, runner=runner)

    def video_sink(self, info: VideoInfo) -> AnnotatedVideoSink | None:
        if self.video is None:
            return None
        output = self.config.output
        return AnnotatedVideoSink(self.video, info, codec=output.codec, preset=output.preset, crf=output.crf,
                                  overwrite=self.overwrite)

    def telemetry_sink(self) -> TelemetrySink | None:
        return None if self.telemetry is None else TelemetrySink(self.telemetry, overwrite=self.overwrite)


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
    with Session.open(video, config, source_options, limit=frames, threads=threads) as session:
        yield from session.results(needs=ANNOTATED if annotate else NOTHING)
    if lost := session.lost:
        raise StreamError(lost)
