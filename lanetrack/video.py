"""Video I/O through imageio-ffmpeg's bundled ffmpeg: probing, a threaded frame reader and an
H.264 MP4 sink that writes to a temporary file and only takes the final name when complete.

Decoding and encoding run in ffmpeg subprocesses; a thread on each side keeps the pipes full
while the Python side processes a frame, so the three overlap.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Self

import imageio_ffmpeg
import numpy as np

from lanetrack.outputs import WriteBehind, check_target, finish, temporary_path

READ_AHEAD_FRAMES = 8
WRITE_BEHIND_FRAMES = 8
_END = object()


class VideoError(RuntimeError):
    """A video that cannot be read or written; the message is meant for the user."""


@dataclass(frozen=True)
class VideoInfo:
    """Size, rate and (estimated) length of a video."""

    width: int
    height: int
    fps: float
    frame_count: int | None = None

    @property
    def size(self) -> tuple[int, int]:
        return self.width, self.height

    @property
    def duration_s(self) -> float | None:
        return None if self.frame_count is None else self.frame_count / self.fps


def _check_readable(path: Path) -> None:
    if not path.exists():
        raise VideoError(f"input not found: {path}")
    if not path.is_file():
        raise VideoError(f"input is not a file: {path}")
    if path.stat().st_size == 0:
        raise VideoError(f"input is empty (0 bytes): {path}")


def _open(path: Path) -> tuple[Iterator[bytes], VideoInfo]:
    _check_readable(path)
    reader = imageio_ffmpeg.read_frames(str(path), pix_fmt="bgr24")
    try:
        meta = next(reader)
    except (OSError, RuntimeError, StopIteration) as exc:
        reader.close()
        reason = str(exc).strip().splitlines()[-1] if str(exc).strip() else "no video stream"
        raise VideoError(f"cannot read video {path}: {reason}") from None
    width, height = (int(v) for v in meta["size"])
    fps = float(meta.get("fps") or 0) or 25.0
    duration = meta.get("duration")
    count = round(float(duration) * fps) if duration else None
    return reader, VideoInfo(width, height, fps, count)


def probe(path: Path | str) -> VideoInfo:
    """Size, frame rate and estimated frame count of a video file."""
    reader, info = _open(Path(path))
    reader.close()
    return info


def read_frames(path: Path | str, limit: int | None = None) -> tuple[VideoInfo, Iterator[np.ndarray]]:
    """Open a video; return its info and a generator of read-only BGR frames (H, W, 3) uint8.

    A background thread decodes up to READ_AHEAD_FRAMES ahead. Closing the generator (or
    leaving a `for` loop early) stops the thread and the ffmpeg process.
    """
    reader, info = _open(Path(path))
    shape = (info.height, info.width, 3)
    frames: queue.Queue = queue.Queue(maxsize=READ_AHEAD_FRAMES)
    stop = threading.Event()

    def decode() -> None:
        try:
            for index, raw in enumerate(reader):
                if stop.is_set() or (limit is not None and index >= limit):
                    break
                frames.put(np.frombuffer(raw, np.uint8).reshape(shape))
        except Exception as exc:  # noqa: BLE001 - handed to the consumer below
            frames.put(exc)
        finally:
            reader.close()
            frames.put(_END)

    thread = threading.Thread(target=decode, name="lanetrack-decode", daemon=True)
    thread.start()

    def generate() -> Iterator[np.ndarray]:
        try:
            while (item := frames.get()) is not _END:
                if isinstance(item, Exception):
                    raise VideoError(f"decoding {path} failed: {item}") from None
                yield item
        finally:
            stop.set()
            while thread.is_alive():
                try:
                    frames.get(timeout=0.05)
                except queue.Empty:
                    pass
            thread.join()

    return info, generate()


class VideoSink:
    """H.264 MP4 writer used as a context manager.

    Frames go to a hidden temporary file in the target folder; a clean exit renames it to the
    final name, an exception deletes it, and KeyboardInterrupt finalizes it (playable) under
    `partial_path(path)`. `frames_written` counts what went out. Encoding runs in a thread.
    """

    def __init__(self, path: Path | str, info: VideoInfo, *, codec: str = "libx264",
                 preset: str = "veryfast", crf: int = 23, overwrite: bool = False) -> None:
        self.path = Path(path)
        check_target(self.path, overwrite)
        self.info = info
        self.codec, self.preset, self.crf = codec, preset, crf
        self.frames_written = 0
        self.final_path: Path | None = None
        self._tmp = temporary_path(self.path)
        self._encoder: WriteBehind | None = None

    def __enter__(self) -> Self:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        writer = imageio_ffmpeg.write_frames(
            str(self._tmp), self.info.size, fps=self.info.fps, codec=self.codec, quality=None,
            pix_fmt_in="bgr24", macro_block_size=1, ffmpeg_log_level="error",
            output_params=["-preset", self.preset, "-crf", str(self.crf)],
        )
        writer.send(None)
        self._encoder = WriteBehind(writer.send, name="lanetrack-encode", maxsize=WRITE_BEHIND_FRAMES,
                                    finish=writer.close)
        return self

    def write(self, frame: np.ndarray) -> None:
        """Queue one BGR frame of the sink's size for encoding."""
        if self._encoder.error is not None:
            raise VideoError(f"encoding {self.path} failed: {self._encoder.error}")
        if frame.shape != (self.info.height, self.info.width, 3):
            raise ValueError(f"frame shape {frame.shape} does not match {self.info.width}x{self.info.height}")
        self._encoder.put(np.ascontiguousarray(frame))
        self.frames_written += 1

    def __exit__(self, exc_type, exc, tb) -> None:
        self._encoder.close()
        error = self._encoder.error
        failed = exc_type or (VideoError if error is not None else None)
        self.final_path = finish(self._tmp, self.path, failed, self.frames_written)
        if exc_type is None and error is not None:
            raise VideoError(f"encoding {self.path} failed: {error}")
