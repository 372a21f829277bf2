"""The batch's default worker count: the usable cores over the cores one worker keeps busy, and
that figure measured on a real video, its decoder's CPU included."""

from __future__ import annotations

from lanetrack.batch.worker_count import WORKER_CORES_TELEMETRY, WORKER_CORES_VIDEO, default_workers, measure_worker_cores


def test_the_default_counts_a_worker_as_more_than_one_core():
    assert WORKER_CORES_VIDEO > WORKER_CORES_TELEMETRY > 1  # the encoder's threads, the decoder's
    assert default_workers(video=False, cores=2) == 1  # two workers were measured slower than one here
    assert default_workers(video=True, cores=2) == 1
    assert [default_workers(video=False, cores=cores) for cores in (1, 4, 16)] == [1, 2, 8]
    assert [default_workers(video=True, cores=cores) for cores in (1, 4, 16)] == [1, 1, 4]
    assert 1 <= default_workers(video=False)  # this machine's usable cores


def test_a_worker_keeps_more_than_its_tracker_thread_busy(udacity_clip):
    # the decoder (a process of its own) and the reader thread run beside the tracker's thread
    assert measure_worker_cores(str(udacity_clip), video=False, frames=40) > 1.2
