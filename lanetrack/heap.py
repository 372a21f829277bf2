"""Keep frame-sized buffers in the C heap, where freed ones are reused, instead of fresh pages.

glibc serves each allocation above its mmap threshold (128 KiB at first, raised as such blocks
are freed) with new pages from the kernel and unmaps it when freed, and it returns heap memory
above its trim threshold to the kernel. A frame loop allocates and frees several such arrays a
frame (the annotated frame alone is 2.7 MB at 1280x720), so each came back as pages the kernel
faults in and zeroes one by one. Raising both thresholds above any per-frame buffer lets freed
blocks be reused: about 1.2 ms less CPU a frame on the 2-core machine the README's benchmark
figures come from. Memory stays flat: the heap keeps what one frame's buffers need, reused.
"""

from __future__ import annotations

import ctypes
from functools import cache

M_TRIM_THRESHOLD = -1  # glibc's mallopt parameters (malloc.h)
M_MMAP_THRESHOLD = -3
MIB = 1 << 20
MMAP_THRESHOLD_BYTES = 32 * MIB  # glibc's upper limit on 64-bit; a 4K frame is 25 MB
TRIM_THRESHOLD_BYTES = 64 * MIB  # free heap kept for reuse before it goes back to the kernel


@cache
def keep_frame_buffers_in_heap() -> bool:
    """Set this process's malloc thresholds once (glibc only); False where they cannot be set
    (another C library), which changes only the speed."""
    try:
        mallopt = ctypes.CDLL(None).mallopt  # the C library this interpreter runs on
    except (OSError, AttributeError, TypeError):  # no such C function; Windows has no CDLL(None)
        return False
    mallopt.argtypes, mallopt.restype = (ctypes.c_int, ctypes.c_int), ctypes.c_int
    return bool(mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES)) and bool(
        mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD_BYTES))
