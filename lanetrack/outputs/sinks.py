"""Sinks: where frame results go. A sink is opened, written one `FrameResult` at a time, in frame
order, and closed, as a context manager (`lanetrack.engine.loop.run` does all three). A sink
declares the drawing it shows (`needs`: the drawn frame "annotated", the bird's-eye "minimap"), so
the run loop draws each frame once, and only when some sink shows it.

Every file sink checks its target when built (so a refused output fails before any work),
writes to a hidden temporary file and takes the final name only when closed after a clean run;
after Ctrl+C it keeps what it wrote under a `.partial` name (`lanetrack.io.files`).
The Rerun sink (`lanetrack.outputs.rerun_sink.RerunSink`) is one too; it lives apart, as the only module
that imports rerun.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any, Literal, Protocol, Self

from lanetrack.frame import FrameResult
from lanetrack.io.video import VideoInfo, VideoSink
from lanetrack.outputs.telemetry import TelemetryWriter
from lanetrack.outputs.telemetry_files import telemetry_writer
from lanetrack.outputs.tusimple import tusimple_record

Drawing = Literal["annotated", "minimap"]  # a result's `annotated` frame, its `minimap` view
ANNOTATED: frozenset[Drawing] = frozenset({"annotated"})
NOTHING: frozenset[Drawing] = frozenset()


class Sink(Protocol):
    """`open()`, `write(result)` per frame, `close(failure)`; `with sink:` opens and closes it,
    telling `close` the exception type that ended the block (None after a clean run). `needs`:
    the drawing it reads from each result (none by default)."""

    needs: frozenset[Drawing] = NOTHING

    def open(self) -> None: ...

    def write(self, result: FrameResult) -> None: ...

    def close(self, failure: type[BaseException] | None = None) -> None: ...

    def __enter__(self) -> Self:
        self.open()
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: object, tb: object) -> None:
        self.close(exc_type)


class JsonLinesSink(Sink):
    """One JSON object per frame, `line(result)`, in a JSON Lines file."""

    def __init__(self, path: Path | str, *, overwrite: bool = False) -> None:
        self._writer: Any = TelemetryWriter(path, overwrite=overwrite)  # or a Parquet one (TelemetrySink)

    @property
    def final_path(self) -> Path | None:
        """Where the file is once closed (None before, or when nothing was kept)."""
        return self._writer.final_path

    def line(self, result: FrameResult) -> dict[str, Any]:
        raise NotImplementedError

    def open(self) -> None:
        self._writer.__enter__()

    def write(self, result: FrameResult) -> None:
        self._writer.write(self.line(result))

    def close(self, failure: type[BaseException] | None = None) -> None:
        self._writer.__exit__(failure, None, None)


class TelemetrySink(JsonLinesSink):
    """The telemetry (`FrameRecord`, docs/telemetry.md), one object per frame: Parquet
    for a `.parquet` file (`lanetrack.outputs.parquet`), else JSON Lines."""

    def __init__(self, path: Path | str, *, overwrite: bool = False) -> None:
        self._writer = telemetry_writer(path, overwrite=overwrite)

    def line(self, result: FrameResult) -> dict[str, Any]:
        return result.record.to_dict()


class TuSimpleSink(JsonLinesSink):
    """Predictions in the TuSimple lane benchmark format, one line per frame, named
    `<name>#<frame index>`."""

    def __init__(self, path: Path | str, name: str, *, overwrite: bool = False) -> None:
        super().__init__(path, overwrite=overwrite)
        self.name = name

    def line(self, result: FrameResult) -> dict[str, Any]:
        record = result.record.to_dict()
        return tusimple_record(record, f"{self.name}#{result.index}", sum(result.timings_ms.values()),
                               record["rows"])


class AnnotatedVideoSink(Sink):
    """The annotated frames (the run loop's `annotator` draws them) as an H.264 MP4 of the
    input's size and rate (`lanetrack.io.video.VideoSink` encodes them on its own thread)."""

    needs = ANNOTATED

    def __init__(self, path: Path | str, info: VideoInfo, *, codec: str = "libx264", preset: str = "veryfast",
                 crf: int = 23, overwrite: bool = False) -> None:
        self.video = VideoSink(path, info, codec=codec, preset=preset, crf=crf, overwrite=overwrite)

    @property
    def final_path(self) -> Path | None:
        return self.video.final_path

    @property
    def frames_written(self) -> int:
        return self.video.frames_written

    def open(self) -> None:
        self.video.__enter__()

    def write(self, result: FrameResult) -> None:
        if result.annotated is None:
            raise ValueError("an annotated video needs drawn frames: run the loop with an annotator")
        self.video.write(result.annotated)

    def close(self, failure: type[BaseException] | None = None) -> None:
        self.video.__exit__(failure, None, None)


class ProgressBar(Protocol):
    """A progress display (tqdm's interface)."""

    def update(self, n: float | None = 1) -> bool | None: ...

    def close(self) -> None: ...


class Progress(Sink):
    """Counts the frames written and hands the count to `report` (the frames done since its last
    call) at most every `interval_s` (0: on every frame); `flush` hands over the rest (its caller
    does, after the run: a report may raise the interrupt that stops a batch, which must not land
    in a sink's close). `bar` makes a progress display as the sink opens: it is updated with every
    report and closed with the sink."""

    def __init__(self, report: Callable[[int], object] | None = None, *, interval_s: float = 0.0,
                 bar: Callable[[], ProgressBar] | None = None) -> None:
        self.report, self.interval_s, self._make_bar = report, interval_s, bar
        self._bar: ProgressBar | None = None
        self.pending, self.last = 0, time.monotonic()

    def open(self) -> None:
        if self._make_bar is not None:
            self._bar = self._make_bar()

    def write(self, result: FrameResult) -> None:
        self.pending += 1
        if time.monotonic() - self.last >= self.interval_s:
            self.flush()

    def flush(self) -> None:
        if self.pending:
            if self.report is not None:
                self.report(self.pending)
            if self._bar is not None:
                self._bar.update(self.pending)
        self.pending, self.last = 0, time.monotonic()

    def close(self, failure: type[BaseException] | None = None) -> None:
        if self._bar is not None:
            self._bar.close()


def drawing_needed(sinks: Iterable[Sink]) -> frozenset[Drawing]:
    """What of the drawing any of `sinks` shows."""
    return frozenset().union(*(sink.needs for sink in sinks))
