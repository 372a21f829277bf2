"""Render a synthetic scene and track it in-process: its ground truth and the pipeline's telemetry."""

from __future__ import annotations

from lanetrack.config import LanetrackConfig
from lanetrack.engine.pipeline import Pipeline
from lanetrack.frame import Frame
from lanetrack.io.video import VideoInfo
from lanetrack.synth.renderer import renderer_for
from lanetrack.synth.scenarios import Scene


def render_and_track(scene: Scene, config: LanetrackConfig) -> tuple[list[dict], list[dict]]:
    """The scene's truth and the telemetry records, frame by frame, with no video file between."""
    renderer = renderer_for(scene, config)
    pipeline = Pipeline(config, VideoInfo(scene.size[0], scene.size[1], scene.fps, scene.frame_count))
    truth, telemetry = [], []
    for index in range(scene.frame_count):
        rendered = renderer.frame(index)
        truth.append(rendered.truth)
        frame = Frame(index, index / scene.fps, rendered.image, 0.0)
        telemetry.append(pipeline.process(frame).record.to_dict())
    return truth, telemetry
