"""lanetrack: real-time dashcam lane tracking (README, "Python API").

    import lanetrack
    for result in lanetrack.track("video.mp4", config="configs/udacity.toml"):
        print(result.index, result.record.offset_m, result.record.radius_m)

The names below load on first use, so that a prepare worker process (which imports
`lanetrack.workers`) does not import the tracker, the sinks and the rest with this package.
"""

from __future__ import annotations

from importlib import import_module
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from lanetrack.config import LanetrackConfig, load_config
    from lanetrack.live_source import SourceOptions, StreamError, open_source
    from lanetrack.loop import RunSummary, results, run, track
    from lanetrack.overlay import LaneAnnotator
    from lanetrack.pipeline import FrameResult, Pipeline
    from lanetrack.rerun_sink import RerunSink
    from lanetrack.runner import ParallelRunner
    from lanetrack.sinks import AnnotatedVideoSink, Sink, TelemetrySink, TuSimpleSink
    from lanetrack.sources import Frame, frames_in_memory, video_frames
    from lanetrack.telemetry import FrameRecord

_WHERE = {
    "LanetrackConfig": "config", "load_config": "config",
    "SourceOptions": "live_source", "StreamError": "live_source", "open_source": "live_source",
    "track": "loop", "run": "loop", "results": "loop", "RunSummary": "loop",
    "LaneAnnotator": "overlay",
    "Pipeline": "pipeline", "FrameResult": "pipeline",
    "RerunSink": "rerun_sink",
    "ParallelRunner": "runner",
    "Sink": "sinks", "AnnotatedVideoSink": "sinks", "TelemetrySink": "sinks", "TuSimpleSink": "sinks",
    "Frame": "sources", "frames_in_memory": "sources", "video_frames": "sources",
    "FrameRecord": "telemetry",
}
__all__ = [
    "AnnotatedVideoSink", "Frame", "FrameRecord", "FrameResult", "LaneAnnotator", "LanetrackConfig",
    "ParallelRunner", "Pipeline", "RerunSink", "RunSummary", "Sink", "SourceOptions", "StreamError",
    "TelemetrySink", "TuSimpleSink", "frames_in_memory", "load_config", "open_source", "results", "run",
    "track", "video_frames",
]


def __getattr__(name: str) -> Any:
    if name not in _WHERE:
        raise AttributeError(f"module 'lanetrack' has no attribute {name!r}")
    return getattr(import_module(f"lanetrack.{_WHERE[name]}"), name)
