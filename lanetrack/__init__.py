"""lanetrack: real-time dashcam lane tracking (README, "Python API").

    import lanetrack
    for result in lanetrack.track(lanetrack.SAMPLE_VIDEO, config="udacity"):
        print(result.index, result.record.offset_m, result.record.radius_m)

The names below load on first use, so that a prepare worker process (which imports
`lanetrack.engine.workers`) does not import the sinks, the sources and the rest with this package.
"""

from __future__ import annotations

from importlib import import_module
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from lanetrack.config import SAMPLE_VIDEO, LanetrackConfig, load_config
    from lanetrack.engine.loop import RunSummary, results, run
    from lanetrack.engine.pipeline import Pipeline
    from lanetrack.engine.runner import ParallelRunner
    from lanetrack.engine.session import Session, VideoJob, track
    from lanetrack.errors import LanetrackError
    from lanetrack.frame import Frame, FrameRecord, FrameResult
    from lanetrack.outputs.annotator import LaneAnnotator
    from lanetrack.outputs.rerun_sink import RerunSink
    from lanetrack.outputs.sinks import AnnotatedVideoSink, Sink, TelemetrySink, TuSimpleSink
    from lanetrack.sources.ffmpeg_input import SourceOptions, StreamError
    from lanetrack.sources.files import frames_in_memory, video_frames
    from lanetrack.sources.live import open_source

_WHERE = {
    "LanetrackConfig": "config", "load_config": "config", "SAMPLE_VIDEO": "config",
    "SourceOptions": "sources.ffmpeg_input", "StreamError": "sources.ffmpeg_input", "open_source": "sources.live",
    "track": "engine.session", "Session": "engine.session", "VideoJob": "engine.session",
    "LanetrackError": "errors", "run": "engine.loop", "results": "engine.loop", "RunSummary": "engine.loop",
    "LaneAnnotator": "outputs.annotator",
    "Pipeline": "engine.pipeline", "FrameResult": "frame",
    "RerunSink": "outputs.rerun_sink",
    "ParallelRunner": "engine.runner",
    "Sink": "outputs.sinks", "AnnotatedVideoSink": "outputs.sinks", "TelemetrySink": "outputs.sinks", "TuSimpleSink": "outputs.sinks",
    "Frame": "frame", "frames_in_memory": "sources.files", "video_frames": "sources.files",
    "FrameRecord": "frame",
}
__all__ = [
    "SAMPLE_VIDEO", "AnnotatedVideoSink", "Frame", "FrameRecord", "FrameResult", "LaneAnnotator", "LanetrackConfig",
    "LanetrackError", "ParallelRunner", "Pipeline", "RerunSink", "RunSummary", "Session", "Sink", "SourceOptions",
    "StreamError", "TelemetrySink", "TuSimpleSink", "VideoJob", "frames_in_memory", "load_config", "open_source",
    "results", "run", "track", "video_frames",
]


def __getattr__(name: str) -> Any:
    if name not in _WHERE:
        raise AttributeError(f"module 'lanetrack' has no attribute {name!r}")
    return getattr(import_module(f"lanetrack.{_WHERE[name]}"), name)
