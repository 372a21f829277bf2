"""What the tests read from a run's outputs while and after it runs: the frames an MP4 holds,
and waits for a run to reach a point (frames encoded, records written) before a test acts on it,
so that a signal or a fault lands at that point however loaded the machine is.

A run writes its outputs under temporary names in the output's folder (`.<stem>.<pid>.tmp<suffix>`)
and renames them once complete; the waits watch those temporary files."""

from __future__ import annotations

import subprocess
import time
from collections.abc import Callable
from pathlib import Path

import imageio_ffmpeg

# An MP4's temporary file holds its header (tens of bytes) as soon as the first frame reaches the
# encoder, then grows in blocks of encoded frames: past this size, frames are in it.
ENCODED_BYTES = 64 * 1024
WAIT_TIMEOUT_S = 120.0  # generous: the waits end as soon as the point is reached
POLL_S = 0.02


def frame_count(path: Path) -> int:
    """The frames an MP4 holds, decoded."""
    return imageio_ffmpeg.count_frames_and_secs(str(path))[0]


def temporary_outputs(output: Path) -> list[Path]:
    """The temporary files of a run writing `output` (any suffix)."""
    return list(output.parent.glob(f".{output.stem}.*.tmp*"))


def records_written(telemetry: Path) -> int:
    """The records a run writing `telemetry` has in its temporary file so far (its lines reach
    the file in the writer's buffer-sized blocks)."""
    return sum(path.read_bytes().count(b"\n") for path in temporary_outputs(telemetry))


def when_written(telemetry: Path, then: Callable[..., object], *args: object, records: int = 12,
                 timeout_s: float = 60.0) -> None:
    """Call `then(*args)` once the run writing `telemetry` has that many records in its
    temporary file (or after `timeout_s`)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and records_written(telemetry) < records:
        time.sleep(POLL_S)
    then(*args)


def wait_for_encoded_frames(video: Path, process: subprocess.Popen, *, timeout_s: float = WAIT_TIMEOUT_S) -> None:
    """Until the run `process` writing `video` has encoded frames into its temporary MP4; fails
    if the run ends or the time runs out first."""
    deadline = time.monotonic() + timeout_s
    while not any(path.suffix == ".mp4" and path.stat().st_size > ENCODED_BYTES for path in temporary_outputs(video)):
        assert process.poll() is None, f"the run ended before writing frames: {process.communicate()[1]}"
        assert time.monotonic() < deadline, f"no frames encoded into {video.name} within {timeout_s} s"
        time.sleep(POLL_S)
