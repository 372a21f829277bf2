"""Rerun flags shared by `lanetrack live` and `lanetrack process`, and the sink they ask for."""

from __future__ import annotations

import argparse
import os
import socket
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Protocol

from lanetrack.config import LanetrackConfig
from lanetrack.geometry.birdseye import Birdseye
from lanetrack.outputs.rerun_settings import (
    DEFAULT_GRPC_PORT,
    DEFAULT_WEB_PORT,
    JPEG_QUALITY,
    LOOPBACK,
    VIEWER_MEMORY_LIMIT,
    grpc_url,
)

from ..errors import UserError
from .source_options import input_label

if TYPE_CHECKING:
    from lanetrack.outputs.rerun_sink import RerunSink

SERVE_POLL_S = 0.5


class SinkOpener(Protocol):
    """Makes the Rerun sink of a run: its config, the pipeline's geometry, and whether it shows
    the annotated frames."""

    def __call__(self, config: LanetrackConfig, birdseye: Birdseye, *, overlay: bool = True) -> RerunSink: ...


def add_rerun_options(parser: argparse.ArgumentParser) -> None:
    group = parser.add_argument_group("Rerun viewer")
    target = group.add_mutually_exclusive_group()
    target.add_argument("--serve", action="store_true",
                        help="serve the stream (gRPC) and a web viewer, print the URL to open (headless/remote)")
    target.add_argument("--connect", metavar="URL", default=None,
                        help="send to a running viewer, e.g. rerun+http://127.0.0.1:9876/proxy")
    group.add_argument("--save", type=Path, default=None, metavar="FILE.rrd",
                       help="record to a file (open it later with: rerun FILE.rrd)")
    group.add_argument("--port", type=int, default=DEFAULT_GRPC_PORT,
                       help=f"gRPC port of --serve or of the spawned viewer (default {DEFAULT_GRPC_PORT})")
    group.add_argument("--bind", default=LOOPBACK, metavar="ADDRESS",
                       help=f"address the --serve stream listens on (default {LOOPBACK}: this machine only;"
                            " 0.0.0.0 for every interface)")
    group.add_argument("--web-port", type=int, default=DEFAULT_WEB_PORT,
                       help=f"HTTP port of the --serve web viewer (default {DEFAULT_WEB_PORT})")
    group.add_argument("--memory-limit", default=VIEWER_MEMORY_LIMIT, metavar="LIMIT",
                       help="memory the viewer (or the --serve buffer) may use before dropping the oldest"
                            " data, e.g. 25%% or 4GB (default %(default)s)")
    group.add_argument("--jpeg-quality", type=int, default=JPEG_QUALITY, choices=range(1, 101), metavar="1-100",
                       help=f"quality of the streamed images (default {JPEG_QUALITY})")
    group.add_argument("--raw-images", action="store_true",
                       help="stream exact, uncompressed, full-size images (about 2.3 MB a 1280x720 frame on disk)")


def has_display() -> bool:
    """Whether a desktop viewer can open: always on macOS/Windows, with X11 or Wayland on Linux."""
    if sys.platform in ("darwin", "win32"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def rerun_sink_factory(args: argparse.Namespace, *,
                       spawn_by_default: bool = False) -> SinkOpener | None:
    """What opens the sink the Rerun flags ask for (None without any flag), given the run's config
    and the pipeline's geometry (with `overlay`, it shows the annotated frames too). Decided before the input opens, and rerun-sdk imported then too: its import
    takes a second or more, and a live source's frames start to arrive as it opens.

    With --serve the URL to open is printed as the sink opens, so every command shows it the same
    way, and the stream stays up after the video until Ctrl+C.

    With `spawn_by_default` (`lanetrack live`) a desktop viewer is spawned unless --serve or
    --connect is given; without a display that is an error, unless --save alone was asked for.
    """
    live_target = args.serve or args.connect is not None
    spawn = spawn_by_default and not live_target
    if spawn and not has_display():
        if args.save is None:
            raise UserError("no display to open a viewer on: use --serve (then open the printed URL)"
                            " or --save FILE.rrd")
        spawn = False  # headless with --save: record only
    if not (spawn or live_target or args.save):
        return None
    from lanetrack.outputs.rerun_sink import RerunSink  # rerun-sdk takes seconds to import: only when asked

    def open_sink(config: LanetrackConfig, birdseye: Birdseye, *, overlay: bool = True) -> RerunSink:
        sink = RerunSink(
            config, birdseye, overlay=overlay, save=args.save, spawn=spawn, serve=args.serve, connect=args.connect, port=args.port,
            web_port=args.web_port, memory_limit=args.memory_limit, jpeg_quality=args.jpeg_quality,
            raw_images=args.raw_images, recording_name=input_label(args.input), overwrite=args.overwrite,
            linger=keep_serving if args.serve else None,
            bind=args.bind,
        )
        if sink.url:
            print(f"Rerun web viewer: {sink.url}", flush=True)
            print(f"  native viewer: rerun --connect {grpc_url(sink.port)}", flush=True)
            if args.bind == LOOPBACK:
                print(f"  from another machine: an SSH tunnel to ports {sink.port} and {sink.web_port}"
                      " (or --bind 0.0.0.0)", flush=True)
            else:
                print(f"  from another machine: {socket.gethostname()} instead of {LOOPBACK}", flush=True)
        return sink

    return open_sink


def keep_serving(sink: RerunSink) -> None:
    """Keep a --serve stream up after the video so viewers can still open it, until Ctrl+C."""
    print("video done; still serving, press Ctrl+C to stop", flush=True)
    try:
        while True:
            time.sleep(SERVE_POLL_S)
    except KeyboardInterrupt:
        print("stopped serving", flush=True)
