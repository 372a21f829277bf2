"""The pipeline pays its detector's start-up when built, before any clock starts, so the video's
first frame does not."""

from __future__ import annotations

from lanetrack.config import load_config
from lanetrack.engine.detectors import DETECTORS, DetectorKind, SlidingWindowDetector
from lanetrack.engine.pipeline import Pipeline
from lanetrack.io.video import VideoInfo
from lanetrack.sources.files import frames_in_memory
from lanetrack.synth.renderer import renderer_for
from lanetrack.synth.scenarios import scenario


def test_the_detector_is_warmed_up_when_the_pipeline_is_built(monkeypatch):
    calls: list[str] = []

    class Seen(SlidingWindowDetector):
        def prepare(self, image):
            calls.append("frame" if image.any() else "black frame")
            return super().prepare(image)

    monkeypatch.setitem(DETECTORS, "tracker", DetectorKind(Seen, lambda: calls.append("warm-up")))
    config = load_config("udacity")
    renderer = renderer_for(scenario("easy_straight", duration_s=0.2), config)
    images = [renderer.frame(index).image for index in range(3)]
    pipeline = Pipeline(config, VideoInfo(images[0].shape[1], images[0].shape[0], 25.0))
    assert calls == ["warm-up", "black frame"]  # the one-time costs, paid before the first frame
    results = list(pipeline.results(frames_in_memory(images, 25.0)))
    assert calls[2:] == ["frame"] * 3 and all(result.lane.detected for result in results)
