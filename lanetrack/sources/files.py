"""Frame sources: what feeds the pipeline. A source is any iterable of `Frame`s in source order.

Each frame carries its index in the source (a live source that drops frames skips indices, so
the index still says which frame it was), its time in the video, when it arrived here
(`time.perf_counter()` seconds: what a latency is measured from) and what happened at the source
since the frame before (a live stream's reconnects). Live sources: `lanetrack.sources.live`.
"""

from __future__ import annotations

import time
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import TypeVar

import numpy as np

from lanetrack.frame import Frame
from lanetrack.io.video import FrameReader, VideoInfo

T = TypeVar("T")


def frames_in_memory(images: Iterable[np.ndarray], fps: float) -> Iterator[Frame]:
    """Frames of images already in memory, the i-th at i / fps seconds."""
    for index, image in enumerate(images):
        yield Frame(index, index / fps, image, time.perf_counter())


class VideoFrames(Iterator[Frame]):
    """The frames of a video file, decoded ahead on a thread (`lanetrack.io.video.FrameReader`):
    the i-th at i / fps seconds. Close it (or read it to the end) to stop the decoder.
    `decoder_threads`: see `FrameReader`'s `threads`."""

    def __init__(self, path: Path | str, limit: int | None = None, *, decoder_threads: int | None = None) -> None:
        self.reader = FrameReader(path, limit, threads=decoder_threads)
        self.info = self.reader.info
        self._next_index = 0

    def __next__(self) -> Frame:
        image = next(self.reader)
        index, self._next_index = self._next_index, self._next_index + 1
        return Frame(index, index / self.info.fps, image, time.perf_counter())

    def close(self) -> None:
        self.reader.close()

    def loss_report(self) -> str | None:
        """What the decoder lost, if anything (after the last frame)."""
        return self.reader.loss_report()


def video_frames(path: Path | str, limit: int | None = None, *,
                 decoder_threads: int | None = None) -> tuple[VideoInfo, VideoFrames]:
    """A video file's info and its frames (at most `limit`; `decoder_threads`: see `FrameReader`)."""
    frames = VideoFrames(path, limit, decoder_threads=decoder_threads)
    return frames.info, frames


def paced(items: Iterable[T], fps: float) -> Iterator[T]:
    """Yield items no faster than `fps` (a file played as a camera would deliver it); when
    behind, go on at once rather than burst to catch up."""
    period = 1.0 / fps
    due = time.perf_counter()
    for item in items:
        delay = due - time.perf_counter()
        if delay > 0:
            time.sleep(delay)
        yield item
        due = max(due + period, time.perf_counter())
