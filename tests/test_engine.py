"""The frame loop: the overlapped `run` gives exactly what frame-by-frame `process` gives, keeps
frame order, passes errors through and leaves no worker processes, threads or shared memory
behind."""

from __future__ import annotations

import multiprocessing
import os
import threading

import cv2
import numpy as np
import pytest

from lanetrack import workers
from lanetrack.config import CONFIG_DIR, load_config
from lanetrack.engine import STAGES, LaneEngine
from lanetrack.synth import renderer_for, scenario
from lanetrack.video import VideoInfo
from lanetrack.workers import PrepareWorkers, SharedFrames, WorkerError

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


def _shared_blocks() -> set[str]:
    return set(os.listdir("/dev/shm")) if os.path.isdir("/dev/shm") else set()


def _leftovers(threads: set, blocks: set) -> tuple:
    """What a run left behind: threads, child processes and shared-memory blocks it made."""
    return _worker_threads() - threads, multiprocessing.active_children(), _shared_blocks() - blocks


def _same_as(expected: list, results: list) -> None:
    assert [r.index for r in results] == list(range(len(expected)))
    assert all(set(r.timings_ms) == set(STAGES) for r in results)
    for got, want in zip(results, expected, strict=True):
        assert got.lane.source == want.lane.source
        assert got.left_x == want.left_x and got.right_x == want.right_x
        assert np.array_equal(got.mask, want.mask)
        assert np.array_equal(got.minimap, want.minimap)


@pytest.fixture(scope="module")
def expected(clip) -> list:
    info, frames = clip
    sequential = LaneEngine(CONFIG, info, threads=1)
    return [sequential.process(frame, index) for index, frame in enumerate(frames)]


def test_overlapped_run_equals_frame_by_frame(clip, expected):
    info, frames = clip
    threads, blocks = _worker_threads(), _shared_blocks()
    overlapped = list(LaneEngine(CONFIG, info, threads=3).run(frames))  # two workers, frames copied
    _same_as(expected, overlapped)
    assert all(r.lane.detected for r in overlapped[5:])
    assert _leftovers(threads, blocks) == (set(), [], set())


def test_shared_frames_and_frames_prepared_here_give_the_same(clip, expected, monkeypatch):
    """Frames read from a SharedFrames block, and frames the calling thread prepares because the
    worker is busy (one frame queued at most), come out as frame by frame."""
    info, frames = clip
    threads, blocks = _worker_threads(), _shared_blocks()
    prepared_here = []
    original = LaneEngine._prepare
    monkeypatch.setattr(workers, "QUEUED_PER_WORKER", 1)
    monkeypatch.setattr(LaneEngine, "_prepare", lambda self, *a: prepared_here.append(a[1]) or original(self, *a))
    with SharedFrames(frames, frames[0].shape, len(frames)) as shared, LaneEngine(CONFIG, info, threads=2) as engine:
        first = list(engine.run(shared))
        pid = {process.pid for process in multiprocessing.active_children()}
        engine.reset()
        second = list(engine.run(shared))
        assert {process.pid for process in multiprocessing.active_children()} == pid  # started once
        usage = engine.worker_usage()
    _same_as(expected, first)
    _same_as(expected, second)
    assert 0 < len(prepared_here) < 2 * len(frames)
    assert len(usage) == 1 and usage[0].cpu_s > 0 and usage[0].private_mb > 10  # numpy, OpenCV, masks
    assert _leftovers(threads, blocks) == (set(), [], set())


def test_a_worker_error_is_raised_for_its_frame_and_the_worker_goes_on(clip):
    info, frames = clip
    work_size = LaneEngine(CONFIG, info, threads=1).birdseye.work_size
    with SharedFrames(frames, frames[0].shape, 2) as shared:
        pool = PrepareWorkers(CONFIG, info.size, work_size, 1, slots=3)
        try:
            bad = pool.submit(shared[0], shared, 7)  # no frame 7: the worker's IndexError
            good = pool.submit(shared[1], shared, 1)
            with pytest.raises(IndexError):
                pool.collect(bad, {})
            timings = {}
            assert pool.collect(good, timings).shape == work_size[::-1]
            assert set(timings) == {"warp", "threshold"}
        finally:
            pool.close()


def test_a_dead_worker_is_a_clear_error(clip):
    info, frames = clip
    blocks = _shared_blocks()
    with LaneEngine(CONFIG, info, threads=2) as engine:
        victim = multiprocessing.active_children()[0]
        victim.kill()
        victim.join()
        with pytest.raises(WorkerError, match=rf"prepare worker {victim.pid} exited \(code -9\)"):
            list(engine.run(frames))
    assert multiprocessing.active_children() == [] and _shared_blocks() == blocks


def test_telemetry_only_runs_skip_the_drawing_and_match(clip):
    info, frames = clip
    drawn = list(LaneEngine(CONFIG, info).run(frames))
    undrawn = list(LaneEngine(CONFIG, info, draw=False).run(frames))
    assert all(r.annotated is None and r.minimap is None for r in undrawn)
    assert [(r.left_x, r.right_x) for r in undrawn] == [(r.left_x, r.right_x) for r in drawn]
    assert all(set(r.timings_ms) == set(STAGES) for r in undrawn)


def test_stopping_early_and_errors_leave_nothing_behind(clip, monkeypatch):
    info, frames = clip
    threads, blocks = _worker_threads(), _shared_blocks()
    opencv_threads = cv2.getNumThreads()
    results = LaneEngine(CONFIG, info, threads=2).run(frames)
    assert next(results).index == 0
    results.close()
    assert _leftovers(threads, blocks) == (set(), [], set())
    bad = [*frames[:5], frames[5][:100], *frames[6:]]
    for queued in (workers.QUEUED_PER_WORKER, 1):  # the later frames on the worker, or some here
        monkeypatch.setattr(workers, "QUEUED_PER_WORKER", queued)
        done = []  # the frames before the bad one come out first, whoever prepared them
        with pytest.raises(ValueError, match="frame 5 has shape"):
            done.extend(result.index for result in LaneEngine(CONFIG, info, threads=2).run(bad))
        assert done == [0, 1, 2, 3, 4]
    assert _leftovers(threads, blocks) == (set(), [], set())
    assert cv2.getNumThreads() == opencv_threads


def test_a_worker_that_cannot_start_is_a_clear_error(clip, tmp_path):
    """Its calibration file vanished after the engine was built: the worker says why, and
    nothing is left running or allocated."""
    info, _ = clip
    calibration = tmp_path / "camera.json"
    calibration.write_bytes(CONFIG.camera.calibration.read_bytes())
    config = CONFIG.model_copy(update={"camera": CONFIG.camera.model_copy(update={"calibration": calibration})})
    engine = LaneEngine(config, info, threads=2)
    calibration.unlink()
    blocks = _shared_blocks()
    with pytest.raises(WorkerError, match="could not start: CalibrationError: .*camera.json"), engine:
        pass
    assert multiprocessing.active_children() == [] and _shared_blocks() == blocks
