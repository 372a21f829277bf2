"""A file read in real time is paced at its frame rate, and a slow consumer is not caught up
with a burst afterwards."""

from __future__ import annotations

import time

import numpy as np
import pytest

from lanetrack.sources.files import paced

pytestmark = [pytest.mark.slow, pytest.mark.realtime]  # paced on the wall clock


def test_paced_keeps_the_frame_rate_without_bursts():
    fps, count = 50.0, 6
    started = time.perf_counter()
    assert list(paced(range(count), fps)) == list(range(count))
    assert time.perf_counter() - started >= (count - 1) / fps * 0.95
    stamps = []
    for _ in paced(range(3), fps):
        time.sleep(3 / fps)  # a slow consumer: no catching up afterwards
        stamps.append(time.perf_counter())
    assert np.diff(stamps).min() >= 3 / fps * 0.95

