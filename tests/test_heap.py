"""Frame-sized buffers are reused from the heap once `keep_frame_buffers_in_heap` has run."""

from __future__ import annotations

import platform
import subprocess
import sys

import pytest

# Copy a 1280x720 frame 50 times with three copies alive, as an engine's frames in flight are,
# and print the page faults a copy costs (a fresh interpreter: the setting is process-wide).
FAULTS_PER_COPY = """
import resource, sys
import numpy as np
from lanetrack.heap import keep_frame_buffers_in_heap
if sys.argv[1] == "keep":
    assert keep_frame_buffers_in_heap()
frame = np.ones((720, 1280, 3), np.uint8)
alive = [frame.copy() for _ in range(3)]
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(50):
    alive.append(frame.copy())
    alive.pop(0)
print((resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before) / 50)
"""


def _faults_per_copy(mode: str) -> float:
    done = subprocess.run([sys.executable, "-c", FAULTS_PER_COPY, mode], capture_output=True, text=True,
                          check=True)
    return float(done.stdout)


@pytest.mark.skipif(platform.libc_ver()[0] != "glibc", reason="the thresholds are glibc's")
def test_frame_copies_stop_faulting_in_fresh_pages() -> None:
    default, kept = _faults_per_copy("default"), _faults_per_copy("keep")
    assert default > 30, f"the default allocator faulted only {default} pages a copy: nothing to compare"
    assert kept < default / 3, f"{kept} page faults a copy with the heap kept, {default} without"
