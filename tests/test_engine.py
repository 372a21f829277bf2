"""The frame loop: the overlapped `run` gives exactly what frame-by-frame `process` gives, keeps
frame order, passes errors through and leaves no worker threads, processes or shared memory
behind."""

from __future__ import annotations

import multiprocessing
import os
import signal
import threading
from pathlib import Path

import cv2
import numpy as np
import pytest

from lanetrack.config import CONFIG_DIR, load_config
from lanetrack.engine import STAGES, LaneEngine
from lanetrack.prepare import PrepareError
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


SHARED_MEMORY = Path("/dev/shm")  # Linux: where multiprocessing's shared memory lives


def _workers() -> tuple[set[threading.Thread], set[str]]:
    """The threads besides the main one, and the shared-memory blocks (Linux; empty elsewhere)."""
    threads = {thread for thread in threading.enumerate() if thread is not threading.main_thread()}
    blocks = {path.name for path in SHARED_MEMORY.glob("psm_*")} if SHARED_MEMORY.is_dir() else set()
    return threads, blocks


def _left_behind(before: tuple[set[threading.Thread], set[str]]) -> list:
    """Threads, shared memory and prepare processes that were not there `before`."""
    threads, blocks = _workers()
    processes = [p for p in multiprocessing.active_children() if p.name == "lanetrack-prepare"]
    return [*(threads - before[0]), *(blocks - before[1]), *processes]


def test_overlapped_run_equals_frame_by_frame(clip):
    info, frames = clip
    sequential = LaneEngine(CONFIG, info, threads=1)
    expected = [sequential.process(frame, index) for index, frame in enumerate(frames)]
    before = _workers()
    overlapped = list(LaneEngine(CONFIG, info, threads=3).run(frames))
    assert [r.index for r in overlapped] == list(range(len(frames)))
    assert all(set(r.timings_ms) == set(STAGES) for r in overlapped)
    for got, want in zip(overlapped, expected, strict=True):
        assert got.lane.source == want.lane.source
        assert got.left_x == want.left_x and got.right_x == want.right_x
        assert np.array_equal(got.mask, want.mask)
        assert np.array_equal(got.minimap, want.minimap)
    assert all(r.lane.detected for r in overlapped[5:])
    assert _left_behind(before) == []


def test_telemetry_only_runs_skip_the_drawing_and_match(clip):
    info, frames = clip
    drawn = list(LaneEngine(CONFIG, info).run(frames))
    undrawn = list(LaneEngine(CONFIG, info, draw=False).run(frames))
    assert all(r.annotated is None and r.minimap is None for r in undrawn)
    assert [(r.left_x, r.right_x) for r in undrawn] == [(r.left_x, r.right_x) for r in drawn]
    assert all(set(r.timings_ms) == set(STAGES) for r in undrawn)


def test_stopping_early_and_errors_leave_nothing_behind(clip):
    info, frames = clip
    before = _workers()
    opencv_threads = cv2.getNumThreads()
    results = LaneEngine(CONFIG, info, threads=2).run(frames)
    assert next(results).index == 0
    results.close()
    assert _left_behind(before) == []
    bad = [*frames[:5], frames[5][:100], *frames[6:]]
    with pytest.raises(ValueError, match="frame 5 has shape"):
        list(LaneEngine(CONFIG, info, threads=2).run(bad))
    assert _left_behind(before) == []
    assert cv2.getNumThreads() == opencv_threads


def test_a_prepare_worker_that_dies_stops_the_run_with_a_clear_error(clip):
    info, frames = clip
    before = _workers()
    results = LaneEngine(CONFIG, info, threads=2).run(frames * 4)
    assert next(results).index == 0
    [worker] = [p for p in multiprocessing.active_children() if p.name == "lanetrack-prepare"]
    os.kill(worker.pid, signal.SIGKILL)
    with pytest.raises(PrepareError, match="exited unexpectedly"):
        list(results)
    assert _left_behind(before) == []


def test_workers_started_ahead_serve_the_next_run_and_stop_with_it(clip):
    info, frames = clip
    engine = LaneEngine(CONFIG, info, threads=2)
    engine.start()
    [worker] = [p for p in multiprocessing.active_children() if p.name == "lanetrack-prepare"]
    results = engine.run(frames[:3])
    assert next(results).index == 0
    assert [p for p in multiprocessing.active_children() if p.name == "lanetrack-prepare"] == [worker]
    assert [r.index for r in results] == [1, 2]
    assert not worker.is_alive()
