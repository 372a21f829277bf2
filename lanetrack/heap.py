"""Keep frame-sized buffers in the C heap, where freed ones are reused, instead of fresh pages.

glibc serves each allocation above its mmap threshold (128 KiB at first, raised as such blocks
are freed) with new pages from the kernel and unmaps it when freed, and it returns heap memory
above its trim threshold to the kernel. A frame loop allocates and frees several such arrays a
frame (the annotated frame alone is 2.7 MB at 1280x720), so each came back as pages the kernel
faults in and zeroes one by one. Raising both thresholds above any per-frame buffer lets freed
blocks be reused: about 1.2 ms less CPU a frame on the 2-core machine the README's benchmark
figures come from. Memory stays flat: the heap keeps what one frame's buffers need, reused.

The setting is process-wide: `lanetrack.runner` applies it for a run and restores glibc's
defaults after (glibc cannot report the thresholds in force, nor turn its dynamic mmap threshold
back on once one is set; 128 KiB is where both start).
"""

from __future__ import annotations

import ctypes
from collections.abc import Callable
from functools import cache

M_TRIM_THRESHOLD = -1  # glibc's mallopt parameters (malloc.h)
M_MMAP_THRESHOLD = -3
KIB, MIB = 1 << 10, 1 << 20
MMAP_THRESHOLD_BYTES = 32 * MIB  # glibc's upper limit on 64-bit; a 4K frame is 25 MB
TRIM_THRESHOLD_BYTES = 64 * MIB  # free heap kept for reuse before it goes back to the kernel
DEFAULT_THRESHOLD_BYTES = 128 * KIB  # glibc's initial mmap and trim thresholds


@cache
def _mallopt() -> Callable[[int, int], int] | None:
    """glibc's `mallopt`, or None under another C library."""
    try:
        mallopt = ctypes.CDLL(None).mallopt  # the C library this interpreter runs on
    except (OSError, AttributeError, TypeError):  # no such C function; Windows has no CDLL(None)
        return None
    mallopt.argtypes, mallopt.restype = (ctypes.c_int, ctypes.c_int), ctypes.c_int
    return mallopt


def _set_thresholds(mmap_bytes: int, trim_bytes: int) -> bool:
    mallopt = _mallopt()
    return mallopt is not None and bool(mallopt(M_MMAP_THRESHOLD, mmap_bytes)) and bool(
        mallopt(M_TRIM_THRESHOLD, trim_bytes))


def keep_frame_buffers_in_heap() -> bool:
    """Raise this process's malloc thresholds (glibc only); False where they cannot be set
    (another C library), which changes only the speed."""
    return _set_thresholds(MMAP_THRESHOLD_BYTES, TRIM_THRESHOLD_BYTES)


def restore_default_heap() -> None:
    """Put glibc's initial thresholds back (a no-op under another C library)."""
    _set_thresholds(DEFAULT_THRESHOLD_BYTES, DEFAULT_THRESHOLD_BYTES)
