"""Thumbnails of chosen frames of an annotated MP4, as inline JPEG data URIs for a report.

The annotated MP4 holds one frame per telemetry record, in order, so a frame is asked for by
its position in the telemetry (not by its source index, which a live source's drops leave gaps
in). lanetrack's reader decodes from the start, so only up to the last frame asked for is read.
"""

from __future__ import annotations

import base64
from collections.abc import Sequence
from pathlib import Path

import cv2

from lanetrack.io.video import FrameReader

THUMBNAIL_WIDTH_PX = 320
JPEG_QUALITY = 72
MAX_THUMBNAILS = 12  # per page: each is ~10 kB


def spread(positions: Sequence[int], count: int = MAX_THUMBNAILS) -> list[int]:
    """At most `count` of `positions` (sorted, unique), evenly spaced over them."""
    unique = sorted(set(positions))
    if len(unique) <= count:
        return unique
    return [unique[round(i * (len(unique) - 1) / (count - 1))] for i in range(count)]


def thumbnails(video: Path, positions: Sequence[int], *, threads: int | None = None) -> dict[int, str]:
    """`{position: "data:image/jpeg;base64,..."}` for the frames at `positions` of `video`
    (positions past its end are left out)."""
    wanted = set(positions)
    if not wanted:
        return {}
    found: dict[int, str] = {}
    reader = FrameReader(video, limit=max(wanted) + 1, threads=threads)
    try:
        for position, frame in enumerate(reader):
            if position in wanted:
                height, width = frame.shape[:2]
                size = (THUMBNAIL_WIDTH_PX, max(1, round(height * THUMBNAIL_WIDTH_PX / width)))
                small = cv2.resize(frame, size, interpolation=cv2.INTER_AREA)
                ok, jpeg = cv2.imencode(".jpg", small, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
                if ok:
                    found[position] = "data:image/jpeg;base64," + base64.b64encode(jpeg.tobytes()).decode()
    finally:
        reader.close()
    return found
