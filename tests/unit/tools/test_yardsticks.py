"""ffmpeg alone on one thread, the yardsticks of lanetrack's CPU a frame: measured on a real clip."""

from __future__ import annotations

from lanetrack.config import load_config
from lanetrack.tools.yardsticks import measure_yardsticks


def test_a_transcode_costs_more_cpu_than_decoding_alone(udacity_clip):
    sticks = measure_yardsticks(udacity_clip, load_config(), frames=25)
    assert sticks.frames == 25 and 0 < sticks.decode_cpu_ms < sticks.transcode_cpu_ms
