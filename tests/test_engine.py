"""The frame loop: the overlapped `run` gives exactly what frame-by-frame `process` gives, keeps
frame order, passes errors through and leaves no worker threads behind."""

from __future__ import annotations

import threading
import time

import cv2
import numpy as np
import pytest

from lanetrack.config import CONFIG_DIR, load_config
from lanetrack.engine import STAGES, LaneEngine
from lanetrack.synth import renderer_for, scenario
from lanetrack.video import VideoInfo

CONFIG = load_config(CONFIG_DIR / "udacity.toml")
FRAMES = 24


@pytest.fixture(scope="module")
def clip() -> tuple[VideoInfo, list[np.ndarray]]:
    scene = scenario("gentle_curves", size=(640, 360), duration_s=FRAMES / 25)
    renderer = renderer_for(scene, CONFIG)
    info = VideoInfo(scene.size[0], scene.size[1], scene.fps, scene.frame_count)
    return info, [renderer.frame(index).image for index in range(scene.frame_count)]


def _worker_threads() -> set[threading.Thread]:
    return {thread for thread in threading.enumerate() if thread is not threading.main_thread()}


def test_overlapped_run_equals_frame_by_frame(clip):
    info, frames = clip
    sequential = LaneEngine(CONFIG, info, threads=1)
    expected = [sequential.process(frame, index) for index, frame in enumerate(frames)]
    before = _worker_threads()
    overlapped = list(LaneEngine(CONFIG, info, threads=3).run(frames))
    assert [r.index for r in overlapped] == list(range(len(frames)))
    assert all(set(r.timings_ms) == set(STAGES) for r in overlapped)
    for got, want in zip(overlapped, expected, strict=True):
        assert got.lane.source == want.lane.source
        assert got.left_x == want.left_x and got.right_x == want.right_x
        assert np.array_equal(got.mask, want.mask)
        assert np.array_equal(got.minimap, want.minimap)
    assert all(r.lane.detected for r in overlapped[5:])
    assert _worker_threads() <= before


def test_telemetry_only_runs_skip_the_drawing_and_match(clip):
    info, frames = clip
    drawn = list(LaneEngine(CONFIG, info).run(frames))
    undrawn = list(LaneEngine(CONFIG, info, draw=False).run(frames))
    assert all(r.annotated is None and r.minimap is None for r in undrawn)
    assert [(r.left_x, r.right_x) for r in undrawn] == [(r.left_x, r.right_x) for r in drawn]
    assert all(set(r.timings_ms) == set(STAGES) for r in undrawn)


class SlowWorkers(LaneEngine):
    """Worker threads take long over each frame, so the calling thread prepares the later queued
    frames itself (the bad one among them) before the worker's frame is done."""

    def _prepare(self, frame, index, time_s=None):
        if threading.current_thread() is not threading.main_thread():
            time.sleep(0.05)
        return super()._prepare(frame, index, time_s)


def test_stopping_early_and_errors_leave_no_threads(clip):
    info, frames = clip
    before = _worker_threads()
    opencv_threads = cv2.getNumThreads()
    results = LaneEngine(CONFIG, info, threads=2).run(frames)
    assert next(results).index == 0
    results.close()
    assert _worker_threads() <= before
    bad = [*frames[:5], frames[5][:100], *frames[6:]]
    for engine in (LaneEngine(CONFIG, info, threads=2), SlowWorkers(CONFIG, info, threads=2)):
        done = []  # the frames before the bad one come out first, whichever thread prepared it
        with pytest.raises(ValueError, match="frame 5 has shape"):
            done.extend(result.index for result in engine.run(bad))
        assert done == [0, 1, 2, 3, 4]
    assert _worker_threads() <= before
    assert cv2.getNumThreads() == opencv_threads
