"""The run loop: every frame reaches every sink, also when a stop signal arrives mid-frame."""

from __future__ import annotations

import os
import signal

import pytest

from lanetrack.config import load_config
from lanetrack.engine.loop import run
from lanetrack.engine.pipeline import Pipeline
from lanetrack.frame import FrameResult
from lanetrack.io.signals import Interrupted, stop_on_signals
from lanetrack.io.video import VideoInfo
from lanetrack.outputs.sinks import Sink
from lanetrack.sources.files import frames_in_memory
from lanetrack.synth.renderer import renderer_for
from lanetrack.synth.scenarios import scenario

SIZE = (320, 180)
STOP_AT = 3  # the frame during which the first sink's write is interrupted


class Recording(Sink):
    """Keeps the frame indices written to it; `stop_at`: send SIGTERM to this process from
    inside `write` of that frame, as a `kill` landing between two sinks' writes would."""

    def __init__(self, stop_at: int | None = None) -> None:
        self.indices: list[int] = []
        self.stop_at, self.closed_by = stop_at, "open"

    def open(self) -> None:
        pass

    def write(self, result: FrameResult) -> None:
        self.indices.append(result.index)
        if result.index == self.stop_at:
            os.kill(os.getpid(), signal.SIGTERM)

    def close(self, failure: type[BaseException] | None = None) -> None:
        self.closed_by = failure.__name__ if failure else "clean"


def test_a_stop_between_two_sinks_writes_still_reaches_the_later_sinks():
    config = load_config()
    scene = scenario("easy_straight", size=SIZE, duration_s=0.4)
    renderer = renderer_for(scene, config)
    images = [renderer.frame(index).image for index in range(scene.frame_count)]
    pipeline = Pipeline(config, VideoInfo(*SIZE, scene.fps, len(images)))
    first, second = Recording(stop_at=STOP_AT), Recording()
    with stop_on_signals(), pytest.raises(Interrupted) as stopped:
        run(frames_in_memory(images, scene.fps), pipeline, [first, second])
    assert stopped.value.signum == signal.SIGTERM
    assert first.indices == second.indices == list(range(STOP_AT + 1))
    assert first.closed_by == second.closed_by == "Interrupted"
