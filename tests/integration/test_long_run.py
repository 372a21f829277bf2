"""A long run keeps its memory flat: `lanetrack process` over a 20 000-frame generated video at
160x90 (the sample looped), its resident memory sampled from /proc as it runs. After the warm-up
(the first fifth of the run: allocator pools, the encoder's lookahead) the resident set must stay
within a few MiB; a leak of one small array a frame would add tens of MiB over the run.
It takes minutes, so it runs only when asked: `LANETRACK_LONG_RUN=1 python -m pytest
tests/integration/test_long_run.py -s` prints the figures.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import imageio_ffmpeg
import numpy as np
import pytest

from lanetrack.config import SAMPLE_VIDEO as SAMPLE
from tests.support.paths import PROJECT_ROOT

FRAMES = 20_000
WARM_UP_SHARE = 0.2
FLAT_MIB = 8.0  # allowed spread of the resident set after the warm-up
SAMPLE_PERIOD_S = 0.25


def rss_mib(pid: int) -> float | None:
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return None
    kib = next((int(line.split()[1]) for line in status.splitlines() if line.startswith("VmRSS:")), None)
    return None if kib is None else kib / 1024


@pytest.mark.slow
@pytest.mark.skipif(not os.environ.get("LANETRACK_LONG_RUN"), reason="minutes long: set LANETRACK_LONG_RUN=1 to run it")
def test_memory_stays_flat_over_20000_frames(tmp_path):
    ffmpeg = imageio_ffmpeg.get_ffmpeg_exe()
    small = tmp_path / "small.mp4"
    subprocess.run([ffmpeg, "-v", "error", "-i", str(SAMPLE), "-vf", "scale=160:90", "-c:v", "libx264",
                    "-preset", "ultrafast", str(small)], check=True, timeout=120)
    long = tmp_path / "long.mp4"
    loops = FRAMES // 250
    subprocess.run([ffmpeg, "-v", "error", "-stream_loop", str(loops - 1), "-i", str(small), "-c", "copy",
                    str(long)], check=True, timeout=120)
    assert imageio_ffmpeg.count_frames_and_secs(str(long))[0] == FRAMES
    process = subprocess.Popen([sys.executable, "-m", "lanetrack_cli", "process", str(long), "-o",
                                str(tmp_path / "out.mp4"), "--telemetry", str(tmp_path / "out.jsonl"), "--quiet"],
                               cwd=PROJECT_ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    samples: list[tuple[float, float]] = []
    started = time.monotonic()
    while process.poll() is None:
        if (rss := rss_mib(process.pid)) is not None:
            samples.append((time.monotonic() - started, rss))
        time.sleep(SAMPLE_PERIOD_S)
    stdout, stderr = process.communicate()
    assert process.returncode == 0, stderr
    assert stdout.startswith(f"{FRAMES} frames")
    times, rss = np.array(samples).T
    after = rss[times >= WARM_UP_SHARE * times[-1]]
    after = after[: int(len(after) * 0.98)]  # not the last moments: the files being finished
    slope_per_run = np.polyfit(np.linspace(0, 1, len(after)), after, 1)[0]
    print(f"\n{FRAMES} frames in {times[-1]:.0f} s; RSS after warm-up {after.min():.2f}-{after.max():.2f} MiB"
          f" (spread {np.ptp(after):.2f}), least-squares trend {slope_per_run:+.2f} MiB over the rest of the run,"
          f" peak {rss.max():.1f} MiB")
    assert np.ptp(after) < FLAT_MIB
