"""Live sources: network streams (any URL the bundled ffmpeg reads), V4L2 cameras, stdin, and
files paced at their frame rate, read by a thread that never lets a delay build up.

Conventions:
- A source frame's `index` counts every frame the reader received, from 0, across reconnects.
  In real-time mode the reader holds at most the newest `keep_frames`, and the pipeline skips a
  frame that has waited longer than one frame interval while a newer one waits: frames that
  come in pairs or a short burst are all processed when the pipeline keeps up on average, and
  when it is slower it gets the newest frame, not a queue. A frame pushed out or skipped is
  *dropped* (counted in `dropped`), so the indices the pipeline sees have gaps exactly where
  frames were dropped. Otherwise the reader waits for the pipeline (every frame, no drops),
  reading up to READ_AHEAD_FRAMES ahead, as a file is read.
- A stream starts with a burst: ffmpeg hands over at once the frames a publisher sent ahead or
  a camera or server buffered (half a second of them from an ffmpeg publisher). For the first
  BURST_S of each session, until the first drop, the real-time reader holds up to BURST_S of
  frames and lets a frame wait up to `burst_wait_s`, so a warm pipeline catches up with the
  burst instead of dropping it; a pipeline that cannot drops from then on as above. At a
  session's end ffmpeg's decoder hands over its last frames at once too: once it has, the frames
  waiting may wait up to `burst_wait_s` as well.
- `arrival_s` is `time.perf_counter()` when the frame's last byte came out of ffmpeg: latency
  is measured from there (decoding inside ffmpeg is before it).
- A URL or camera that stops (ffmpeg ends, or no frame for `connect_timeout_s`) is reopened up to
  `reconnect` times with a doubling wait; each attempt is an event. When none succeeds the
  frames end normally, so every output can be finalized, and `lost` says why. ffmpeg cannot say
  whether a stream ended or its sender died: a killed TCP publisher closes its connection as
  one that finished does (and ffmpeg's own HTTP and RTMP servers even end a finished stream
  with an I/O error). So the rule is the caller's: with reconnects asked for, a stream that
  does not come back is lost, however it ended; with `reconnect=0` a stream that ends (ffmpeg
  exits cleanly) has ended, and only one that failed or went silent is lost. A file or stdin
  simply ends.
"""

from __future__ import annotations

import io
import re
import subprocess
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import replace
from pathlib import Path
from typing import IO, Protocol, Self, cast

import imageio_ffmpeg
import numpy as np

from lanetrack.frame import Frame
from lanetrack.io.video import READ_AHEAD_FRAMES, FfmpegLog, VideoInfo, info_from_header
from lanetrack.sources.ffmpeg_input import (
    DEVICE_PREFIX,
    SourceKind,
    SourceOptions,
    StreamError,
    camera_formats,
    display_name,
    ffmpeg_input_args,
    is_realtime,
    source_kind,
    url_schemes,
)
from lanetrack.sources.files import video_frames

CAMERA_GLOB = "video*"  # V4L2 capture devices: /dev/video0, /dev/video1...
FIRST_BACKOFF_S = 0.5  # wait before the first reconnect; doubled for each further one
MAX_BACKOFF_S = 4.0
BURST_S = 1.0  # how long a session's start burst is given (an ffmpeg publisher sends 0.5 s ahead)
BURST_MAX_BYTES = 256 * 2**20  # the most the reader holds in a burst (a second of 4K would be 750 MB)
_OPEN_ERROR = re.compile(r"Error opening input(?: files)?: (.+)")
_GENERIC_ERRORS = ("Conversion failed", "Error opening", "Error parsing options")  # say nothing of why
# ffmpeg's v4l2 demuxer: the camera lacks the asked format; the descriptor is no V4L2 device
_NO_SUCH_FORMAT = "Cannot find a proper format"
# ffmpeg's MP4 demuxer on a pipe that reached the index (moov) after the media it cannot seek back to
_PARTIAL_MP4 = ": partial file"
PIPED_MP4 = ("an MP4 with its index at the end cannot be read from a pipe: pass the file's path"
             " (or `< FILE`), or remux it with ffmpeg -i IN -c copy -movflags +faststart OUT")
_NOT_A_CAMERA = "Inappropriate ioctl for device"
# "Stream #0:0: Video: rawvideo (YUY2 / 0x32595559), yuyv422, 640x360, ..." or "Video: mjpeg (Baseline), yuvj420p(pc, ...)"
_INPUT_STREAM = re.compile(r"Stream #0:\d+.*?: Video: (?P<codec>\w+)(?: \([^)]*\))*, (?P<pixels>\w+)")
FPS_TOLERANCE = 0.01  # a driver's 1/30 s frame period reads 30 fps, give or take rounding


EventHandler = Callable[[str], None]


class Frames(Protocol):
    """What `open_source` returns: frames to iterate once, `close` to stop reading early, and
    `loss_report` for what the input lost (after the last frame)."""

    def __iter__(self) -> Iterator[Frame]: ...

    def close(self) -> None: ...

    def loss_report(self) -> str | None: ...


class _Session:
    """One ffmpeg process decoding the source to raw BGR frames on its stdout."""

    def __init__(self, spec: str, kind: SourceKind, input_args: list[str], timeout_s: float,
                 size: tuple[int, int] | None = None) -> None:
        self.name, self.kind = display_name(spec), kind
        # on reconnect, frames keep the size the run started with
        scale = ["-s", "{}x{}".format(*size)] if size else []
        command = [imageio_ffmpeg.get_ffmpeg_exe(), "-hide_banner", "-nostats", "-loglevel", "level+info",
                   *input_args, "-map", "0:v:0", *scale, "-fps_mode", "passthrough",
                   "-f", "rawvideo", "-pix_fmt", "bgr24", "pipe:1"]
        self._process = subprocess.Popen(
            command, stdin=None if kind is SourceKind.STDIN else subprocess.DEVNULL,
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, process_group=0,
        )
        self._stdout = cast(io.BufferedReader, self._process.stdout)
        self._log = FfmpegLog(cast(IO[bytes], self._process.stderr), "lanetrack-source-log")
        if not self._log.header_done.wait(timeout_s):
            self.close()
            raise StreamError(f"cannot open {self.name}: no video within {timeout_s:g} s (--connect-timeout)")
        info = info_from_header(self._log.header)
        if info is None:
            self.close()
            raise StreamError(f"cannot open {self.name}: {self.reason()}")
        self.info = info
        self.format = _input_format(self._log.header)

    def reason(self) -> str:
        """Why ffmpeg stopped, in ffmpeg's words (its most specific error line)."""
        self._log.join(timeout=1.0)
        lines = [line for line in self._log.lines if line.strip()]
        if any("matches no streams" in line for line in lines):
            return "no video stream"
        if any(_NO_SUCH_FORMAT in line for line in lines):  # more than the "Invalid argument" after it
            return _NO_SUCH_FORMAT
        if self.kind is SourceKind.STDIN and any(_PARTIAL_MP4 in line for line in lines):
            return PIPED_MP4
        for line in reversed(lines):
            if found := _OPEN_ERROR.search(line):
                return found.group(1)
        errors = [line for line in lines if ("error" in line.lower() or "failed" in line.lower())
                  and not line.startswith(_GENERIC_ERRORS)]
        return (errors or lines or ["ffmpeg ended without a message"])[-1]

    def read_into(self, buffer: np.ndarray) -> bool:
        """Fill `buffer` with the next frame; False at the end of the stream."""
        view, filled = buffer.data.cast("B"), 0
        while filled < len(view):
            count = self._stdout.readinto(view[filled:])
            if not count:
                return False
            filled += count
        return True

    def ended_cleanly(self) -> bool:
        """The process ended with status 0 (the source closed), not an error or a kill."""
        try:
            return self._process.wait(timeout=1.0) == 0
        except subprocess.TimeoutExpired:
            return False

    def kill(self) -> None:
        """Stop ffmpeg; a read in progress on another thread then ends (safe from any thread)."""
        if self._process.poll() is None:
            self._process.kill()

    def close(self) -> None:
        """Stop ffmpeg and release its pipes (from the thread that reads, or once it has stopped)."""
        self.kill()
        self._process.wait()
        if not self._stdout.closed:
            self._stdout.close()
        self._log.join(timeout=1.0)


class LiveSource:
    """Frames of a live source, in arrival order, from a reader thread (see the module).

    Opening waits up to `connect_timeout_s` for the first frame's header and raises
    `StreamError` with one line (refused, unknown scheme, no such device, timeout). Iterate
    for `Frame`s (at most `limit`); what happened at the source before a frame (stream stopped,
    reconnect attempts) is in its `events`, and `on_event` receives each as it happens, from
    the reader thread. `close()` (or leaving a `with` block) stops the thread and ffmpeg.
    """

    def __init__(self, spec: str, options: SourceOptions | None = None, *, limit: int | None = None,
                 on_event: EventHandler | None = None) -> None:
        self.spec, self.limit = spec, limit
        self._on_event = on_event
        self.kind = source_kind(spec)
        self.options = options = options or SourceOptions()
        self.realtime = is_realtime(spec, options)
        if self.kind is SourceKind.FILE and not Path(spec).is_file():
            raise StreamError(f"input not found: {spec}")
        if self.kind is SourceKind.DEVICE and not Path(spec).exists():
            cameras = sorted(map(str, Path(DEVICE_PREFIX).glob(CAMERA_GLOB)))
            raise StreamError(f"camera not found: {spec} ({'cameras here: ' + ', '.join(cameras) if cameras else 'no camera here'})")
        self._input_args = ffmpeg_input_args(spec, self.kind, options)
        self._session = self._open()
        self.info: VideoInfo = self._session.info
        self.received = self.taken = self.dropped = 0
        self.lost: str | None = None  # why the stream ended in an error, once it has
        self._frames: deque[Frame] = deque()
        frame_bytes = self.info.width * self.info.height * 3
        self._burst_frames = max(options.keep_frames, min(round(BURST_S * self.info.fps), BURST_MAX_BYTES // frame_bytes))
        self._burst_until: float | None = None  # end of the session's start burst, from its first frame
        self._session_over = False  # ffmpeg has given its last frame (the end's burst)
        self._events: list[str] = []
        self._done = False
        self._stop = threading.Event()
        self._ready = threading.Condition()
        self._camera_mode_event()
        self._thread = threading.Thread(target=self._read, name="lanetrack-source", daemon=True)
        self._thread.start()

    def _open(self, size: tuple[int, int] | None = None) -> _Session:
        try:
            return _Session(self.spec, self.kind, self._input_args, self.options.connect_timeout_s, size)
        except StreamError as error:
            name = display_name(self.spec)
            if "Protocol not found" in str(error):
                scheme = self.spec.split("://", 1)[0]
                raise StreamError(f"cannot open {name}: unknown scheme {scheme}://"
                                  f" (the bundled ffmpeg reads {', '.join(url_schemes())})") from None
            if self.kind is SourceKind.DEVICE and _NO_SUCH_FORMAT in str(error):
                raise StreamError(f"cannot open {name}: the camera does not offer --input-format"
                                  f" {self.options.input_format} (it offers {camera_formats(self.spec)})") from None
            if self.kind is SourceKind.DEVICE and _NOT_A_CAMERA in str(error):
                raise StreamError(f"cannot open {name}: not a V4L2 camera") from None
            raise

    def _camera_mode_event(self) -> None:
        """Say so when a camera runs at another size or rate than asked: a driver answers a
        mode it lacks with the nearest one it has rather than refuse it."""
        if self.kind is not SourceKind.DEVICE:
            return
        asked = []
        if self.options.input_format and self.options.input_format != self._session.format:
            asked.append(self.options.input_format)
        if self.options.size and self.options.size != self.info.size:
            asked.append("{}x{}".format(*self.options.size))
        if self.options.fps and abs(self.options.fps - self.info.fps) > FPS_TOLERANCE:
            asked.append(f"at {self.options.fps:g} fps")
        if asked:
            self._event(f"the camera gives {self._session.format} {self.info.width}x{self.info.height} at"
                        f" {self.info.fps:g} fps, not the {' '.join(asked)} asked")

    @property
    def reconnectable(self) -> bool:
        return self.kind in (SourceKind.URL, SourceKind.DEVICE)

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def __iter__(self) -> Iterator[Frame]:
        while True:
            with self._ready:
                self._ready.wait_for(lambda: self._frames or self._done)
                if not self._frames:
                    return
                if self.realtime:
                    now = time.perf_counter()
                    wait_s = self.options.burst_wait_s if self._in_burst(now) or self._session_over else 0.0
                    stale_s = now - max(wait_s, 1.0 / self.info.fps)
                    while len(self._frames) > 1 and self._frames[0].arrival_s < stale_s:
                        self._drop_oldest()
                frame = self._frames.popleft()
                events, self._events = self._events, []
                self._ready.notify_all()
            yield replace(frame, events=tuple(events)) if events else frame
            self.taken += 1
            if self.limit is not None and self.taken >= self.limit:
                return

    def loss_report(self) -> str | None:
        """None: what a live source loses, its drops and stops, the run's summary and events say."""
        return None

    def close(self) -> None:
        """Stop reading (safe to call twice)."""
        self._stop.set()
        with self._ready:
            self._ready.notify_all()
        self._session.kill()
        self._thread.join()
        self._session.close()

    def _read(self) -> None:
        try:
            while not self._stop.is_set():
                error = self._read_session()
                if self._stop.is_set():
                    break
                reason = f"{self._noun} ended" if error is None else f"{self._noun} stopped: {error}"
                if self.reconnectable and self._reconnect(reason):
                    continue
                if not self._stop.is_set():
                    self.lost = self._loss(error)
                break
        finally:
            with self._ready:
                self._done = True
                self._ready.notify_all()

    def _loss(self, error: str | None) -> str | None:
        """Why the stream is lost, or None for an end of stream: a stream that stopped in an
        error or went silent is lost; one that ended is lost when it was to be reconnected and
        did not come back (ffmpeg ends alike whether its sender finished or died)."""
        tries = self.options.reconnect if self.reconnectable else 0
        failed = f" ({tries} reconnect attempt{'s' * (tries > 1)} failed)" if tries else ""
        if error is not None:
            return f"{self._noun} stopped: {error}{failed}"
        return f"{self._noun} ended at frame {self.received} and did not come back{failed}" if tries else None

    @property
    def _noun(self) -> str:
        return "camera" if self.kind is SourceKind.DEVICE else "stream"

    def _read_session(self) -> str | None:
        """Read frames until the session ends; None if ffmpeg ended cleanly, else why not."""
        session, shape = self._session, (self.info.height, self.info.width, 3)
        watchdog = None
        if self.reconnectable:  # a stream that goes silent counts as stopped
            watchdog = _Watchdog(self.options.connect_timeout_s, session.kill)
        try:
            while not self._stop.is_set():
                image = np.empty(shape, np.uint8)
                if not session.read_into(image):
                    break
                if watchdog is not None:
                    watchdog.feed()
                image.flags.writeable = False
                index = self.received
                self._deliver(Frame(index, index / self.info.fps, image, time.perf_counter()))
                self.received += 1
        finally:
            if watchdog is not None:
                watchdog.stop()
            with self._ready:
                self._session_over = True
                self._ready.notify_all()
        if watchdog is not None and watchdog.fired:
            return f"no frame for {self.options.connect_timeout_s:g} s"
        return None if session.ended_cleanly() else session.reason()

    def _deliver(self, frame: Frame) -> None:
        with self._ready:
            if self.realtime:
                if self._burst_until is None:  # the session's first frame
                    self._burst_until = frame.arrival_s + BURST_S if self.options.burst_wait_s else 0.0
                keep = self._burst_frames if self._in_burst(frame.arrival_s) else self.options.keep_frames
                while len(self._frames) >= keep:
                    self._drop_oldest()
            else:  # wait for the pipeline, as a file is read
                self._ready.wait_for(lambda: len(self._frames) < READ_AHEAD_FRAMES or self._stop.is_set())
            self._frames.append(frame)
            self._ready.notify_all()

    def _in_burst(self, now_s: float) -> bool:
        return self._burst_until is not None and now_s < self._burst_until

    def _drop_oldest(self) -> None:
        """Drop the oldest frame waiting (under `_ready`); the start burst ends at the first drop."""
        self._frames.popleft()
        self.dropped += 1
        self._burst_until = 0.0

    def _reconnect(self, reason: str) -> bool:
        self._event(f"{reason} at frame {self.received}")
        self._session.close()
        wait_s = FIRST_BACKOFF_S
        for attempt in range(1, self.options.reconnect + 1):
            self._event(f"reconnect {attempt}/{self.options.reconnect} in {wait_s:g} s")
            if self._stop.wait(wait_s):
                return False
            try:
                self._session = self._open(self.info.size)
            except StreamError as error:
                self._event(f"reconnect {attempt}/{self.options.reconnect} failed: {error}")
                wait_s = min(2 * wait_s, MAX_BACKOFF_S)
                continue
            with self._ready:
                self._burst_until = None  # a new session starts with its own burst
                self._session_over = False
            self._event(f"reconnected at frame {self.received}")
            return True
        return False

    def _event(self, text: str) -> None:
        with self._ready:
            self._events.append(text)
        if self._on_event is not None:
            self._on_event(text)


class _Watchdog:
    """Calls `expire` once when `feed` has not been called for `timeout_s`."""

    def __init__(self, timeout_s: float, expire) -> None:
        self.fired = False
        self._timeout_s, self._expire = timeout_s, expire
        self._fed = threading.Event()
        self._stopped = threading.Event()
        self._thread = threading.Thread(target=self._run, name="lanetrack-source-watchdog", daemon=True)
        self._thread.start()

    def feed(self) -> None:
        self._fed.set()

    def stop(self) -> None:
        self._stopped.set()
        self._fed.set()
        self._thread.join()

    def _run(self) -> None:
        while not self._stopped.is_set():
            if not self._fed.wait(self._timeout_s):
                self.fired = True
                self._expire()
                return
            self._fed.clear()


def _input_format(header: list[str]) -> str | None:
    """The input's codec as ffmpeg names it (`mjpeg`, `h264`), or its pixel format for raw video
    (`yuyv422`): what `-input_format` names."""
    stream = next((found for line in header if (found := _INPUT_STREAM.search(line))), None)
    if stream is None:
        return None
    return stream["pixels"] if stream["codec"] == "rawvideo" else stream["codec"]



def open_source(spec: str, options: SourceOptions | None = None, *, limit: int | None = None,
                on_event: EventHandler | None = None) -> tuple[VideoInfo, Frames]:
    """The info and frames (at most `limit`) of any input: a file read frame by frame as it is
    (`lanetrack.sources.files.video_frames`), or a `LiveSource` for a stream, a camera, stdin or a
    file in real time. Close the frames (or finish them) to stop reading."""
    options = options or SourceOptions()
    kind = source_kind(spec)
    if not is_realtime(spec, options) and kind is SourceKind.FILE:
        ffmpeg_input_args(spec, kind, options)  # refuses camera options, which a file would ignore
        return video_frames(spec, limit)
    source = LiveSource(spec, options, limit=limit, on_event=on_event)
    return source.info, source
