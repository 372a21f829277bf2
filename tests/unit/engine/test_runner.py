"""The parallel runner: it gives exactly what the sequential pipeline gives, keeps frame order,
passes errors through, sets its process-wide settings only while open, and leaves none of its
worker processes, threads or shared memory behind."""

from __future__ import annotations

import multiprocessing
import os
import sys
import threading

import cv2
import numpy as np
import pytest

from lanetrack.config import CONFIG_DIR, load_config
from lanetrack.engine import runner as runner_module
from lanetrack.engine import workers
from lanetrack.engine.loop import results
from lanetrack.engine.pipeline import Pipeline
from lanetrack.engine.runner import GIL_SWITCH_INTERVAL_S, ParallelRunner
from lanetrack.engine.workers import PrepareWorkers, SharedFrames, WorkerError
from lanetrack.frame import STAGES, Frame
from lanetrack.io.video import VideoInfo
from lanetrack.outputs.annotator import LaneAnnotator
from lanetrack.sources.files import frames_in_memory
from lanetrack.synth.renderer import renderer_for
from lanetrack.synth.scenarios import scenario

CONFIG = load_config(CONFIG_DIR / "udacity.toml")
FRAMES = 24


@pytest.fixture(scope="module")
def clip() -> tuple[VideoInfo, list[np.ndarray]]:
    scene = scenario("gentle_curves", size=(640, 360), duration_s=FRAMES / 25)
    renderer = renderer_for(scene, CONFIG)
    info = VideoInfo(scene.size[0], scene.size[1], scene.fps, scene.frame_count)
    return info, [renderer.frame(index).image for index in range(scene.frame_count)]


@pytest.fixture
def own_blocks(monkeypatch) -> list[str]:
    """The names of the shared-memory blocks this test creates (other processes' blocks in
    /dev/shm are none of its business)."""
    names: list[str] = []
    original = workers.SharedBlock.__init__

    def recording(block, *args):
        original(block, *args)
        names.append(block.name)

    monkeypatch.setattr(workers.SharedBlock, "__init__", recording)
    return names


def _worker_threads() -> set[threading.Thread]:
    return {thread for thread in threading.enumerate() if thread is not threading.main_thread()}


def _alive(blocks: list[str]) -> set[str]:
    return {name for name in blocks if os.path.exists(f"/dev/shm/{name}")}


def _leftovers(threads: set, blocks: list[str]) -> tuple:
    """What a run left behind: threads, child processes and the shared-memory blocks it made."""
    return _worker_threads() - threads, multiprocessing.active_children(), _alive(blocks)


def _drawn(stages, info: VideoInfo, frames) -> list:
    """The results of `frames` through `stages` (a pipeline or a runner), drawn."""
    annotator = LaneAnnotator(CONFIG, Pipeline(CONFIG, info).birdseye)
    return list(results(frames_in_memory(frames, info.fps), stages, annotator))


def _same_as(expected: list, got_results: list) -> None:
    assert [r.index for r in got_results] == list(range(len(expected)))
    assert all(set(r.timings_ms) == set(STAGES) for r in got_results)
    for got, want in zip(got_results, expected, strict=True):
        assert got.lane.source == want.lane.source
        assert got.left_x == want.left_x and got.right_x == want.right_x
        assert np.array_equal(got.mask, want.mask)
        assert np.array_equal(got.minimap, want.minimap)


@pytest.fixture(scope="module")
def expected(clip) -> list:
    info, frames = clip
    return _drawn(Pipeline(CONFIG, info), info, frames)


@pytest.mark.slow
def test_parallel_run_equals_the_sequential_pipeline(clip, expected, own_blocks):
    info, frames = clip
    threads = _worker_threads()
    with ParallelRunner(Pipeline(CONFIG, info), threads=3) as runner:  # two workers, frames copied
        parallel = _drawn(runner, info, frames)
    _same_as(expected, parallel)
    assert all(r.lane.detected for r in parallel[5:])
    assert own_blocks and _leftovers(threads, own_blocks) == (set(), [], set())


@pytest.mark.slow
def test_shared_frames_and_frames_prepared_here_give_the_same(clip, expected, monkeypatch, own_blocks):
    """Frames read from a SharedFrames block, and frames the calling thread prepares because the
    worker is busy (one frame queued at most), come out as from the sequential pipeline."""
    info, frames = clip
    threads = _worker_threads()
    prepared_here = []
    original = Pipeline.prepare
    monkeypatch.setattr(runner_module, "QUEUED_PER_WORKER", 1)
    monkeypatch.setattr(Pipeline, "prepare", lambda self, frame: prepared_here.append(frame.index) or original(self, frame))
    with SharedFrames(frames, frames[0].shape, len(frames)) as shared, \
            ParallelRunner(Pipeline(CONFIG, info), threads=2, shared=shared) as runner:
        assert shared.index_of(shared[5]) == 5 and shared.index_of(frames[5]) is None  # a copy is not in it
        first = _drawn(runner, info, shared)
        pid = {process.pid for process in multiprocessing.active_children()}
        runner.reset()
        second = _drawn(runner, info, shared)
        assert {process.pid for process in multiprocessing.active_children()} == pid  # started once
        usage = runner.worker_usage()
    _same_as(expected, first)
    _same_as(expected, second)
    assert 0 < len(prepared_here) < 2 * len(frames)
    assert len(usage) == 1 and usage[0].cpu_s > 0 and usage[0].private_mb > 10  # numpy, OpenCV, masks
    assert _leftovers(threads, own_blocks) == (set(), [], set())


@pytest.mark.slow
def test_settings_hold_only_while_the_runner_is_open(clip):
    info, _ = clip
    before = sys.getswitchinterval(), cv2.getNumThreads()
    with ParallelRunner(Pipeline(CONFIG, info), threads=2):
        assert sys.getswitchinterval() == pytest.approx(GIL_SWITCH_INTERVAL_S)
        assert cv2.getNumThreads() == 1
    assert (sys.getswitchinterval(), cv2.getNumThreads()) == before


@pytest.mark.slow
def test_a_worker_error_is_raised_for_its_frame_and_the_worker_goes_on(clip):
    info, frames = clip
    work_size = Pipeline(CONFIG, info).birdseye.work_size
    with SharedFrames(frames, frames[0].shape, 2) as shared:
        pool = PrepareWorkers(CONFIG, info, work_size, 1, slots=3, queued_per_worker=3)
        try:
            bad = pool.submit(shared[0], shared, 7)  # no frame 7: the worker's IndexError
            good = pool.submit(shared[1], shared, 1)
            with pytest.raises(IndexError):
                pool.collect(bad)
            mask, timings = pool.collect(good)
            assert mask.shape == work_size[::-1]
            assert set(timings) == {"warp", "threshold"}
        finally:
            pool.close()


@pytest.mark.slow
def test_a_dead_worker_is_a_clear_error(clip, own_blocks):
    info, frames = clip
    with ParallelRunner(Pipeline(CONFIG, info), threads=2) as runner:
        victim = multiprocessing.active_children()[0]
        victim.kill()
        victim.join()
        with pytest.raises(WorkerError, match=rf"prepare worker {victim.pid} exited \(code -9\)"):
            list(runner.results(frames_in_memory(frames, info.fps)))
    assert multiprocessing.active_children() == [] and _alive(own_blocks) == set()


def test_results_without_an_annotator_are_not_drawn_and_match(clip, expected):
    info, frames = clip
    undrawn = list(results(frames_in_memory(frames, info.fps), Pipeline(CONFIG, info)))
    assert all(r.annotated is None and r.minimap is None for r in undrawn)
    assert [(r.left_x, r.right_x) for r in undrawn] == [(r.left_x, r.right_x) for r in expected]
    assert all(set(r.timings_ms) == set(STAGES) for r in undrawn)


@pytest.mark.slow
def test_stopping_early_and_errors_leave_nothing_behind(clip, monkeypatch, own_blocks):
    info, frames = clip
    threads = _worker_threads()
    opencv_threads = cv2.getNumThreads()
    with ParallelRunner(Pipeline(CONFIG, info), threads=2) as runner:
        stopped = runner.results(frames_in_memory(frames, info.fps))
        assert next(stopped).index == 0
        stopped.close()
        assert [r.index for r in runner.results(frames_in_memory(frames[:3], info.fps))] == [0, 1, 2]
    assert _leftovers(threads, own_blocks) == (set(), [], set())
    bad = [Frame(index, 0.0, image, 0.0) for index, image in enumerate([*frames[:5], frames[5][:100], *frames[6:]])]
    for queued in (runner_module.QUEUED_PER_WORKER, 1):  # the later frames on the worker, or some here
        monkeypatch.setattr(runner_module, "QUEUED_PER_WORKER", queued)
        done = []  # the frames before the bad one come out first, whoever prepared them
        with pytest.raises(ValueError, match="frame 5 has shape"), \
                ParallelRunner(Pipeline(CONFIG, info), threads=2) as runner:
            done.extend(result.index for result in runner.results(bad))
        assert done == [0, 1, 2, 3, 4]
    assert _leftovers(threads, own_blocks) == (set(), [], set())
    assert cv2.getNumThreads() == opencv_threads


@pytest.mark.slow
def test_a_worker_that_cannot_start_is_a_clear_error(clip, tmp_path, own_blocks):
    """Its calibration file vanished after the pipeline was built: the worker says why, and
    nothing is left running or allocated."""
    info, _ = clip
    calibration = tmp_path / "camera.json"
    calibration.write_bytes(CONFIG.camera.calibration.read_bytes())
    config = CONFIG.model_copy(update={"camera": CONFIG.camera.model_copy(update={"calibration": calibration})})
    pipeline = Pipeline(config, info)
    calibration.unlink()
    before = sys.getswitchinterval()
    with pytest.raises(WorkerError, match="could not start: CalibrationFileError: .*camera.json: cannot read"), \
            ParallelRunner(pipeline, threads=2):
        pass
    assert multiprocessing.active_children() == [] and own_blocks and _alive(own_blocks) == set()
    assert sys.getswitchinterval() == before
