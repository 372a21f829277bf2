"""Video I/O through imageio-ffmpeg's bundled ffmpeg: probing, a threaded frame reader and an
H.264 MP4 sink that writes to a temporary file and only takes the final name when complete.

Decoding and encoding run in ffmpeg subprocesses; a thread on each side keeps the pipes full
while the Python side processes a frame, so the three overlap. Both run in their own process
group, so a Ctrl+C in the terminal reaches only lanetrack, which stops them itself: the decoder is killed,
the encoder is given the end of its input, so a partial video is finished (playable).

ffmpeg's own messages are kept, not printed (`FfmpegLog`, the one reader of an ffmpeg's log, also
for the live sources): a video that cannot be read or written fails with ffmpeg's reason line
(`moov atom not found`, `No space left on device`), and the reader counts the decoder's errors
and the frames it decoded, so a damaged input can be reported (`FrameReader.loss_report`).
x264's 4:2:0 needs even sizes: an odd-sized video (1281x721) is encoded padded by one black
column or row (1282x722), its pixels unmoved.
"""

from __future__ import annotations

import queue
import re
import subprocess
import threading
from collections import deque
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Self

import imageio_ffmpeg
import numpy as np

from lanetrack.errors import LanetrackError
from lanetrack.io.files import OutputFile, WriteBehind, check_target
from lanetrack.io.signals import finalizing

READ_AHEAD_FRAMES = 8
ENCODER_FINISH_TIMEOUT_S = 60.0  # a healthy encoder finishes its last frames in seconds
FALLBACK_FPS = 25.0  # a video or stream that does not say its rate (raw H.264, some cameras)
LOG_LINES = 40  # an ffmpeg's last messages kept to explain a failure
LOST_FRAMES_TOLERANCE = 1  # the container's count is duration x fps, rounded: off by one is not a loss
H264_CONTAINERS = (".mp4", ".m4v", ".mov", ".mkv")
PAD_TO_EVEN = "pad=ceil(iw/2)*2:ceil(ih/2)*2"
_END = object()
# a line of ffmpeg's log with `-loglevel level+...`: "[h264 @ 0x55..] [error] text"
_LOG_LINE = re.compile(r"((?:\[[^\]]*\] )*)\[(trace|debug|verbose|info|warning|error|fatal|panic)\] (.*)")
_ERROR_LEVELS = ("error", "fatal", "panic")


class VideoError(LanetrackError, RuntimeError):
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


def _pipe(stream: IO[bytes] | None) -> IO[bytes]:
    """A pipe Popen was asked for (never None then; the check is for the type)."""
    if stream is None:
        raise RuntimeError("ffmpeg was started without the pipe asked for")
    return stream


def _without_context(prefix: str) -> str:
    """`h264` from a log line's "[h264 @ 0x55..] " prefix (the innermost component named)."""
    names = re.findall(r"\[(?:[a-z]+:)?([^\]@/#]+)[^\]]*\]", prefix)
    return names[-1].strip() if names else ""


class FfmpegLog:
    """The log of an ffmpeg run with `-loglevel level+LEVEL`, read on a thread as it comes: its
    header up to the output's video stream (`header`; `header_done` is set once that is known or
    ffmpeg has ended), its error lines (`errors`, counted, and the first, with the component that
    said it) and its last LOG_LINES messages (`lines`, without their components, for the reason
    of a failure)."""

    def __init__(self, stream: IO[bytes], name: str) -> None:
        self.header: list[str] = []
        self.lines: deque[str] = deque(maxlen=LOG_LINES)
        self.errors = 0
        self.first_error: tuple[str, str] | None = None  # component ("h264", "" when none), message
        self.header_done = threading.Event()
        self._output_section = False
        self._thread = threading.Thread(target=self._read, args=(stream,), name=name, daemon=True)
        self._thread.start()

    def _read(self, stream: IO[bytes]) -> None:
        try:
            for raw in stream:
                self._line(raw.decode(errors="replace").rstrip())
        finally:
            stream.close()
            self.header_done.set()

    def _line(self, line: str) -> None:
        match = _LOG_LINE.fullmatch(line)
        if match is None:
            return
        prefix, level, text = match.groups()
        self.lines.append(text)
        if level in _ERROR_LEVELS:
            self.errors += 1
            if self.first_error is None:
                self.first_error = _without_context(prefix), text
        elif not prefix and not self.header_done.is_set():
            self.header.append(text)
            self._output_section |= text.startswith("Output #")
            if self._output_section and " Video: " in text:
                self.header_done.set()

    def first_error_line(self) -> str | None:
        """The first error as "component: message" (the message alone when no component said it)."""
        if self.first_error is None:
            return None
        component, text = self.first_error
        return f"{component}: {text}" if component else text

    def join(self, timeout: float | None = None) -> None:
        self._thread.join(timeout)


def _input_and_output(header: list[str]) -> tuple[list[str], list[str]]:
    split = next((i for i, line in enumerate(header) if line.startswith("Output #")), len(header))
    return header[:split], header[split:]


def info_from_header(header: list[str]) -> VideoInfo | None:
    """The video ffmpeg decodes, from its header: the output's size (what comes out of the pipe),
    the input's rate (FALLBACK_FPS when it says none) and its length; None without a video stream."""
    input_part, output_part = _input_and_output(header)
    inputs = [line for line in input_part if line.lstrip().startswith("Stream #") and " Video: " in line]
    outputs = [line for line in output_part if " Video: " in line]
    size = re.search(r" (\d+)x(\d+)[, ]", outputs[0]) if outputs else None
    if not inputs or size is None:
        return None
    rate = re.search(r" (\d+(?:\.\d+)?) fps", inputs[0]) or re.search(r" (\d+(?:\.\d+)?)k? tbr", inputs[0])
    fps = (float(rate[1]) if rate else 0.0) or FALLBACK_FPS
    duration = next((re.search(r"Duration: (\d+):(\d+):(\d+(?:\.\d+)?)", line) for line in header
                     if "Duration: " in line), None)
    count = None
    if duration:
        seconds = int(duration[1]) * 3600 + int(duration[2]) * 60 + float(duration[3])
        count = round(seconds * fps) if seconds > 0 else None
    return VideoInfo(int(size[1]), int(size[2]), fps, count)


def _file_info(path: Path, log: FfmpegLog) -> VideoInfo:
    info = info_from_header(log.header)
    if info is not None:
        return info
    input_part = _input_and_output(log.header)[0]
    if not any(" Video: " in line for line in input_part) and any(" Audio: " in line for line in input_part):
        raise VideoError(f"{path} has no video stream (audio only)")
    reason = log.first_error_line() or "no video stream"
    if "moov atom not found" in reason:
        reason = "the file is unfinished or truncated (no index: moov atom not found)"
    raise VideoError(f"cannot read video {path}: {reason}")


class FrameReader(Iterator[np.ndarray]):
    """Read-only BGR frames (H, W, 3) uint8 of a video file, decoded by ffmpeg ahead of use.

    A background thread decodes up to READ_AHEAD_FRAMES ahead. `close()` (or leaving a `for` loop
    over it early, then dropping it) stops the thread and ffmpeg. After the last frame,
    `loss_report()` says whether the input lost frames or had decoder errors.

    `threads` caps ffmpeg's decoder and its pixel-format conversion at that many threads each;
    None leaves ffmpeg its default (as many as there are cores), the fastest for one video, while
    a batch running one video per core wants 1, so that its decoders do not compete for the
    cores the other videos run on. The frames are the same either way.
    """

    def __init__(self, path: Path | str, limit: int | None = None, *, threads: int | None = None) -> None:
        self.path = Path(path)
        _check_readable(self.path)
        self.limit = limit
        threading_options = ["-threads", str(threads), "-filter_threads", str(threads)] if threads is not None else []
        command = [imageio_ffmpeg.get_ffmpeg_exe(), "-hide_banner", "-nostdin", "-nostats",
                   "-loglevel", "level+info", *threading_options, "-i", str(self.path),
                   *(["-frames:v", str(limit)] if limit is not None else []),
                   "-f", "rawvideo", "-pix_fmt", "bgr24", "-vcodec", "rawvideo", "-"]
        self._process = subprocess.Popen(command, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                         stderr=subprocess.PIPE, process_group=0)
        self._stdout, stderr = _pipe(self._process.stdout), _pipe(self._process.stderr)
        self._log = FfmpegLog(stderr, "lanetrack-decode-log")
        self._log.header_done.wait()
        try:
            self.info = _file_info(self.path, self._log)
        except VideoError:
            self._stop()
            raise
        self.decoded = 0
        self.finished = False  # every frame was read (not stopped early)
        self._frames: queue.Queue = queue.Queue(maxsize=READ_AHEAD_FRAMES)
        self._stopping = threading.Event()
        self._thread = threading.Thread(target=self._decode, name="lanetrack-decode", daemon=True)
        self._thread.start()

    def _decode(self) -> None:
        shape = (self.info.height, self.info.width, 3)
        size = shape[0] * shape[1] * 3
        try:
            while not self._stopping.is_set():
                raw = self._stdout.read(size)
                if len(raw) < size:
                    break
                self._frames.put(np.frombuffer(raw, np.uint8).reshape(shape))
        except Exception as exc:  # noqa: BLE001 - handed to the consumer
            self._frames.put(exc)
        finally:
            self._frames.put(_END)

    def __next__(self) -> np.ndarray:
        if self.finished or self._stopping.is_set():
            raise StopIteration
        item = self._frames.get()
        if item is _END:
            self._finish()
            raise StopIteration
        if isinstance(item, Exception):
            self.close()
            raise VideoError(f"decoding {self.path} failed: {item}") from None
        self.decoded += 1
        return item

    def _finish(self) -> None:
        self.finished = True
        self._process.wait()
        self._log.join()
        self._thread.join()
        if self.decoded == 0 and self.limit != 0:
            first = self._log.first_error_line()
            reason = f": {first}" if first else ""
            raise VideoError(f"{self.path} has no frame that can be decoded{reason}")

    def expected_frames(self) -> int | None:
        """How many frames the container lists (up to the limit)."""
        count = self.info.frame_count
        if count is None or self.limit is None:
            return count
        return min(count, self.limit)

    def loss_report(self) -> str | None:
        """After the last frame: frames missing against the container's count and the decoder's
        errors, in a line, or None for a clean read."""
        if not self.finished:
            return None
        parts = []
        expected = self.expected_frames()
        if expected is not None and self.decoded < expected - LOST_FRAMES_TOLERANCE:
            parts.append(f"decoded {self.decoded} of the {expected} frames its container lists"
                         " (truncated or damaged?)")
        if self._log.errors:
            parts.append(f"{self._log.errors} decoder error{'s' * (self._log.errors > 1)},"
                         f" the first: {self._log.first_error_line()}")
        return f"{self.path}: " + "; ".join(parts) if parts else None

    def close(self) -> None:
        """Stop decoding (safe to call twice); ffmpeg is killed, it has nothing to save."""
        if self._stopping.is_set():
            return
        self._stopping.set()
        self._stop()
        while self._thread.is_alive():
            try:
                self._frames.get(timeout=0.05)
            except queue.Empty:
                pass
        self._thread.join()

    def _stop(self) -> None:
        if self._process.poll() is None:
            self._process.kill()
        self._process.wait()
        self._stdout.close()
        self._log.join()

    def __del__(self) -> None:
        if getattr(self, "_thread", None) is not None:
            self.close()


def probe(path: Path | str) -> VideoInfo:
    """Size, frame rate and estimated frame count of a video file."""
    reader = FrameReader(path, limit=0)
    reader.close()
    return reader.info


def read_frames(path: Path | str, limit: int | None = None) -> tuple[VideoInfo, FrameReader]:
    """Open a video; return its info and a `FrameReader` of its frames (the first `limit`)."""
    reader = FrameReader(path, limit)
    return reader.info, reader


class _Encoder:
    """An ffmpeg x264 process fed raw BGR frames on its stdin; its log is kept for the reason
    of a failure."""

    def __init__(self, target: Path, info: VideoInfo, codec: str, preset: str, crf: int, *, name: Path) -> None:
        self.name = name  # what messages call the file (the final name, not the temporary one)
        pad = ["-vf", PAD_TO_EVEN] if info.width % 2 or info.height % 2 else []
        command = [imageio_ffmpeg.get_ffmpeg_exe(), "-hide_banner", "-nostdin", "-loglevel", "level+error", "-y",
                   "-f", "rawvideo", "-vcodec", "rawvideo", "-s", f"{info.width}x{info.height}",
                   "-pix_fmt", "bgr24", "-r", f"{info.fps}", "-i", "-", "-an", "-vcodec", codec,
                   "-pix_fmt", "yuv420p", *pad, "-preset", preset, "-crf", str(crf), str(target)]
        self._process = subprocess.Popen(command, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL,
                                         stderr=subprocess.PIPE, process_group=0)
        self._stdin = _pipe(self._process.stdin)
        self._log = FfmpegLog(_pipe(self._process.stderr), "lanetrack-encode-log")

    def send(self, frame: np.ndarray) -> None:
        self._stdin.write(frame.data)

    def finish(self) -> None:
        """End the input and wait for the file to be finished; VideoError with ffmpeg's reason."""
        try:
            self._stdin.close()
        except OSError:
            pass  # it had already stopped reading: the reason is in its log
        if self._wait() != 0:
            raise VideoError(f"encoding {self.name} failed: {self.reason()}")

    def failure(self) -> str:
        """Why the encoder stopped, once it has (its stdin broke)."""
        self._wait()
        return self.reason()

    def _wait(self) -> int:
        try:
            self._process.wait(timeout=ENCODER_FINISH_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            self._process.kill()
            self._process.wait()
        self._log.join()
        return self._process.returncode

    def reason(self) -> str:
        """ffmpeg's first error message, without the component that said it."""
        if self._log.first_error is None:
            return f"ffmpeg stopped with status {self._process.returncode}"
        return self._log.first_error[1]


class VideoSink:
    """H.264 MP4 writer used as a context manager.

    Frames go to a hidden temporary file in the target folder; a clean exit renames it to the
    final name, an exception deletes it, and KeyboardInterrupt finalizes it (playable) under
    `partial_path(path)`. `frames_written` counts what went out. Encoding runs in a thread.
    """

    def __init__(self, path: Path | str, info: VideoInfo, *, codec: str = "libx264",
                 preset: str = "veryfast", crf: int = 23, overwrite: bool = False) -> None:
        self.path = Path(path)
        check_target(self.path, overwrite)  # a folder or a read-only place is said before the extension
        if self.path.suffix.lower() not in H264_CONTAINERS:
            raise VideoError(f"cannot write H.264 video to {self.path}: use one of {', '.join(H264_CONTAINERS)}")
        self._output = OutputFile(self.path, overwrite=overwrite)
        self.info = info
        self.codec, self.preset, self.crf = codec, preset, crf
        self.frames_written = 0
        self.final_path: Path | None = None
        self._encoder: WriteBehind | None = None
        self._ffmpeg: _Encoder | None = None

    def __enter__(self) -> Self:
        try:
            self._ffmpeg = _Encoder(self._output.tmp, self.info, self.codec, self.preset, self.crf, name=self.path)
        except OSError as exc:
            self._output.release()
            raise VideoError(f"cannot start the encoder for {self.path}: {exc}") from None
        self._encoder = WriteBehind(self._ffmpeg.send, name="lanetrack-encode", finish=self._ffmpeg.finish)
        return self

    def _started(self) -> tuple[WriteBehind, _Encoder]:
        """The encoding thread and the ffmpeg process, which `__enter__` starts."""
        assert self._encoder is not None and self._ffmpeg is not None, "a VideoSink writes inside `with`"
        return self._encoder, self._ffmpeg

    def write(self, frame: np.ndarray) -> None:
        """Queue one BGR frame of the sink's size for encoding."""
        encoder, _ = self._started()
        if encoder.error is not None:
            raise self._failure()
        if frame.shape != (self.info.height, self.info.width, 3):
            raise ValueError(f"frame shape {frame.shape} does not match {self.info.width}x{self.info.height}")
        encoder.put(np.ascontiguousarray(frame))
        self.frames_written += 1

    def _failure(self) -> VideoError:
        """The encoder's failure in ffmpeg's words (a broken pipe only says that ffmpeg stopped)."""
        encoder, ffmpeg = self._started()
        error = encoder.error
        if isinstance(error, VideoError):
            return error
        return VideoError(f"encoding {self.path} failed: {ffmpeg.failure()}")

    def __exit__(self, exc_type, exc, tb) -> None:
        encoder, _ = self._started()
        with finalizing():
            encoder.close()
            error = encoder.error
            failed = exc_type or (VideoError if error is not None else None)
            self.final_path = self._output.finish(failed, self.frames_written)
        if exc_type is None and error is not None:
            raise self._failure()
