"""What the live tests read from a real-time run: its summary line and the frames it dropped."""

from __future__ import annotations

import re
from itertools import pairwise

REALTIME_LINE = re.compile(r"^(\d+) frames? processed, (\d+) dropped, latency p50 ([\d.]+) ms,"
                           r" p95 ([\d.]+) ms, max ([\d.]+) ms$", re.M)


def gaps(frames: list[int]) -> int:
    """The frames missing from a run's frame indices: before the first and between the others."""
    return frames[0] + sum(b - a - 1 for a, b in pairwise(frames))
