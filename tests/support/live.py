"""What the live tests read from a run: the real-time summary line, the frames an MP4 holds, the
frames a run dropped, and waits for a run to reach a point (records written) before acting on it."""

from __future__ import annotations

import re
import time
from collections.abc import Callable
from itertools import pairwise
from pathlib import Path

import imageio_ffmpeg

REALTIME_LINE = re.compile(r"^(\d+) frames processed, (\d+) dropped, latency p50 ([\d.]+) ms,"
                           r" p95 ([\d.]+) ms, max ([\d.]+) ms$", re.M)


def frame_count(path: Path) -> int:
    return imageio_ffmpeg.count_frames_and_secs(str(path))[0]


def gaps(frames: list[int]) -> int:
    """The frames missing from a run's frame indices: before the first and between the others."""
    return frames[0] + sum(b - a - 1 for a, b in pairwise(frames))


def records_written(telemetry: Path) -> int:
    """The records a run writing `telemetry` has in its temporary file so far (its lines reach
    the file in the writer's buffer-sized blocks)."""
    return sum(path.read_bytes().count(b"\n") for path in telemetry.parent.glob(f".{telemetry.stem}.*.tmp*"))


def when_written(telemetry: Path, then: Callable[..., object], *args: object, records: int = 12,
                 timeout_s: float = 60.0) -> None:
    """Call `then(*args)` once the run writing `telemetry` has that many records in its
    temporary file (or after `timeout_s`)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and records_written(telemetry) < records:
        time.sleep(0.02)
    then(*args)
