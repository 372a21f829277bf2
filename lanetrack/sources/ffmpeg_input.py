"""What a live input is and how ffmpeg opens it: the spec's kind and names, the options a source
is opened with, ffmpeg's input arguments, and what ffmpeg lists of a camera's formats and of the
URL schemes it reads.

A spec is `-` (stdin), `scheme://...` (a URL), `/dev/...` (a V4L2 camera) or a file's path.
Stdin redirected from a regular file (`< video.mp4`) is that file (`resolve_stdin`): read as a
file, every frame, seekable.
"""

from __future__ import annotations

import os
import re
import stat
import subprocess
from enum import Enum
from functools import cache
from pathlib import Path

import imageio_ffmpeg
from pydantic import BaseModel, ConfigDict, Field

from lanetrack.io.video import VideoError

STDIN = "-"
DEVICE_PREFIX = "/dev/"
# ffmpeg probes a stream for 5 s by default before the first frame comes out; half a second finds
# the size and rate of an H.264 stream (`-fflags nobuffer` instead loses the frames up to the
# next keyframe)
PROBE_US = 500_000
_URL = re.compile(r"^([A-Za-z][A-Za-z0-9+.-]*)://")
_PASSWORD = re.compile(r"(://[^/@:]*):[^/@]*@")
# `-list_formats all`: "[video4linux2,v4l2 @ 0x..] Raw       :     yuyv422 :  YUYV 4:2:2 : 640x360 320x180"
_CAMERA_FORMAT = re.compile(r"\] (?:Raw|Compressed)\s*:\s*(\S+)\s*:.*:\s*(.+?)\s*$")
FORMATS_TIMEOUT_S = 5.0


class StreamError(VideoError):
    """A live source that cannot be opened; the message is one line for the user."""


class SourceKind(Enum):
    FILE = "file"
    URL = "url"
    DEVICE = "device"
    STDIN = "stdin"


def source_kind(spec: str) -> SourceKind:
    """What `spec` names: `-` is stdin, `scheme://...` a URL, `/dev/...` a camera, else a file."""
    if spec == STDIN:
        return SourceKind.STDIN
    if _URL.match(spec):
        return SourceKind.URL
    if spec.startswith(DEVICE_PREFIX):
        return SourceKind.DEVICE
    return SourceKind.FILE


def is_realtime(spec: str, options: SourceOptions) -> bool:
    """Whether `spec` is read in real time: as asked, else for a stream URL or a camera (a file
    or a pipe into stdin is read frame by frame, every frame)."""
    return options.realtime if options.realtime is not None else source_kind(spec) in (SourceKind.URL, SourceKind.DEVICE)


def resolve_stdin(spec: str) -> str:
    """`spec`, or for `-` whose stdin is redirected from a regular file, that file's path (so it
    is read as the file it is: every frame, and an MP4 with its index at the end, which a pipe
    cannot give). A pipe, a terminal, or a file whose path is gone stays `-`."""
    if spec != STDIN:
        return spec
    try:
        opened = os.fstat(0)
        path = os.readlink("/proc/self/fd/0")  # Linux names an open file's path there
        named = os.stat(path)
    except OSError:
        return spec
    same = (named.st_dev, named.st_ino) == (opened.st_dev, opened.st_ino)
    return path if stat.S_ISREG(opened.st_mode) and same else spec


def source_name(spec: str) -> str:
    """A short name for outputs and progress: the file's or camera's stem, `stdin`, or the URL's
    host, port and path with anything unsafe in a file name replaced by `_`."""
    kind = source_kind(spec)
    if kind in (SourceKind.FILE, SourceKind.DEVICE):
        return Path(spec).stem
    if kind is SourceKind.STDIN:
        return "stdin"
    name = re.sub(r"^[^/@]*@", "", _URL.sub("", spec).split("?", 1)[0])  # no user:password in names
    return re.sub(r"[^A-Za-z0-9.-]+", "_", name).strip("_") or "stream"


def display_name(spec: str) -> str:
    """`spec` as messages show it: `stdin` for `-`, a URL's password masked."""
    return "stdin" if spec == STDIN else _PASSWORD.sub(r"\1:***@", spec)


class SourceOptions(BaseModel):
    """How a live source is opened and read."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    realtime: bool | None = Field(
        None, description="keep only the newest frames and drop the rest when the pipeline is slower than the"
                          " source; None: on for URLs and cameras, off for files and stdin (a file in real"
                          " time is paced at its frame rate; a live pipe into stdin needs it on)")
    keep_frames: int = Field(8, ge=1, description="most frames the real-time reader holds for the pipeline"
                                                  " (after a stream's start burst)")
    burst_wait_s: float = Field(0.1, ge=0, description="longest a frame waits for the pipeline in a stream's start"
                                                       " burst (its first second, until the first drop); 0: one"
                                                       " frame interval from the start")
    connect_timeout_s: float = Field(5.0, gt=0, description="longest wait for a stream's first frame, and"
                                                            " for the next frame before it counts as stopped")
    reconnect: int = Field(3, ge=0, description="attempts to reopen a URL or camera that stopped")
    input_format: str | None = Field(None, description="camera pixel format or codec (ffmpeg -input_format)")
    size: tuple[int, int] | None = Field(None, description="camera frame size, width and height (ffmpeg -video_size)")
    fps: float | None = Field(None, gt=0, description="camera frame rate (ffmpeg -framerate)")


def ffmpeg_input_args(spec: str, kind: SourceKind, options: SourceOptions) -> list[str]:
    """The ffmpeg arguments that open `spec` (everything before the output options)."""
    camera = [(flag, value) for flag, value in (("--input-format", options.input_format),
                                                ("--size", options.size), ("--fps", options.fps))
              if value is not None]
    if camera and kind is not SourceKind.DEVICE:
        raise StreamError(f"{camera[0][0]} applies to a camera (/dev/videoN), not to {display_name(spec)}")
    args = []
    if kind is SourceKind.URL:
        args += ["-analyzeduration", str(PROBE_US)]
    elif kind is SourceKind.DEVICE:
        args += ["-f", "v4l2"]
        if options.input_format:
            args += ["-input_format", options.input_format]
        if options.size:
            args += ["-video_size", "{}x{}".format(*options.size)]
        if options.fps:
            args += ["-framerate", f"{options.fps:g}"]
    elif kind is SourceKind.FILE and options.realtime:
        args += ["-re"]  # paced at its frame rate, as a camera would deliver it
    return args + ["-i", "pipe:0" if kind is SourceKind.STDIN else spec]



def camera_formats(device: str) -> str:
    """What a V4L2 camera offers, as ffmpeg lists it: "yuyv422 at 640x360 320x180, mjpeg at ..."."""
    try:
        listing = subprocess.run([imageio_ffmpeg.get_ffmpeg_exe(), "-hide_banner", "-f", "v4l2", "-list_formats", "all",
                                  "-i", device], capture_output=True, text=True, timeout=FORMATS_TIMEOUT_S).stderr
    except subprocess.TimeoutExpired:
        return "formats it did not list in time"
    formats = [f"{found.group(1)} at {found.group(2)}" for found in map(_CAMERA_FORMAT.search, listing.splitlines()) if found]
    return ", ".join(formats) or "no format ffmpeg lists"


@cache
def url_schemes() -> list[str]:
    """URL schemes the bundled ffmpeg reads: its input protocols (not the local ones) and the
    RTSP demuxer's."""
    listing = subprocess.run([imageio_ffmpeg.get_ffmpeg_exe(), "-hide_banner", "-protocols"],
                             capture_output=True, text=True, check=False).stdout
    inputs = listing.split("Input:", 1)[-1].split("Output:", 1)[0].split()
    return sorted({*inputs, "rtsp"} - {"file", "pipe", "fd", "async", "cache", "concat", "concatf", "crypto",
                                       "data", "subfile", "shared"})
