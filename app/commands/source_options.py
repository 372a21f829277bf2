"""The input of `process` and `live`: a video file, a stream URL, a camera or `-` (stdin), and the
options that say how a live source is read."""

from __future__ import annotations

import argparse
from pathlib import Path

from lanetrack.config import SAMPLE_VIDEO
from lanetrack.sources.ffmpeg_input import SourceKind, SourceOptions, display_name, resolve_stdin, source_kind


def _at_least(kind: type[int | float], name: str, minimum: float):
    def parse(text: str):
        try:
            value = kind(text)
        except ValueError:
            value = None
        if value is None or value < minimum:
            raise argparse.ArgumentTypeError(f"{name} must be a number of at least {minimum:g}, got {text!r}")
        return value
    return parse


def _frame_size(text: str) -> tuple[int, int]:
    width, _, height = text.lower().partition("x")
    if not (width.isdigit() and height.isdigit() and int(width) > 0 and int(height) > 0):
        raise argparse.ArgumentTypeError(f"must be WIDTHxHEIGHT, e.g. 1280x720, got {text!r}")
    return int(width), int(height)


INPUT_HELP = ("video file (any format ffmpeg reads), stream URL (rtsp://, rtmp://, http(s)://, udp://, tcp://,"
              " srt://), camera (/dev/video0) or - for stdin")


def add_source_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("input", nargs="?", type=resolve_stdin, default=str(SAMPLE_VIDEO),
                        help=f"{INPUT_HELP} (default: the embedded sample)")
    add_live_options(parser)


def add_live_options(parser: argparse.ArgumentParser, *, realtime_option: bool = True) -> None:
    """How a live source is read (the input argument is the command's own); without
    `realtime_option` a live source is read in real time and a file as it is."""
    live = parser.add_argument_group("live sources")
    if realtime_option:
        live.add_argument("--realtime", action=argparse.BooleanOptionalAction, default=None,
                          help="keep up with the source by dropping frames the pipeline has no time for (default:"
                               " on for streams and cameras; off for files and stdin, so give it for a live pipe;"
                               " on a file it paces the file at its frame rate)")
    else:
        parser.set_defaults(realtime=None)
    default = SourceOptions()
    live.add_argument("--connect-timeout", type=_at_least(float, "--connect-timeout", 0.1),
                      default=default.connect_timeout_s, metavar="S",
                      help=f"seconds to wait for a stream's first frame, and for the next before it counts"
                           f" as stopped (default {default.connect_timeout_s:g})")
    live.add_argument("--reconnect", type=_at_least(int, "--reconnect", 0), default=default.reconnect, metavar="N",
                      help=f"attempts to reopen a stream or camera that stopped, waiting 0.5 s, 1 s, 2 s..."
                           f" between them; one that does not come back ends the run with exit status 1, and"
                           f" with 0 a stream that ends is a normal end (default {default.reconnect})")
    live.add_argument("--input-format", default=None, metavar="FMT",
                      help="camera pixel format or codec, e.g. mjpeg or yuyv422 (ffmpeg -input_format)")
    live.add_argument("--size", type=_frame_size, default=None, metavar="WxH", help="camera frame size")
    live.add_argument("--fps", type=_at_least(float, "--fps", 0.1), default=None, help="camera frame rate")


def source_options(args: argparse.Namespace) -> SourceOptions:
    return SourceOptions(realtime=args.realtime, connect_timeout_s=args.connect_timeout, reconnect=args.reconnect,
                         input_format=args.input_format, size=args.size, fps=args.fps)


def input_label(spec: str | Path) -> str:
    """How progress and outputs name the input: a file by its name, anything else as given
    (a URL's password masked)."""
    spec = str(spec)
    return Path(spec).name if source_kind(spec) is SourceKind.FILE else display_name(spec)


def input_file(spec: str) -> Path | None:
    """The input's path when it is a file (for the checks that no output overwrites it)."""
    return Path(spec) if source_kind(spec) is SourceKind.FILE else None
