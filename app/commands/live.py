"""`lanetrack live`: play a video through the pipeline into the Rerun viewer, in real time."""

from __future__ import annotations

import argparse
import time
from collections.abc import Iterable, Iterator
from contextlib import ExitStack
from typing import TypeVar

from .common import add_config_options, add_input_argument, config_from_args, positive_int
from .rerun_options import add_rerun_options, keep_serving, open_rerun_sink
from lanetrack.engine import LaneEngine
from lanetrack.outputs import check_distinct
from lanetrack.telemetry import frame_record
from lanetrack.video import read_frames

T = TypeVar("T")


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser(
        "live", help="stream every stage to the Rerun viewer as the video plays",
        description="Opens a Rerun viewer (or serves/connects/records with the flags below) and plays the"
                    " video through the pipeline at its frame rate.",
    )
    add_input_argument(parser)
    add_config_options(parser)
    parser.add_argument("--fast", action="store_true", help="as fast as possible, not at the video's frame rate")
    parser.add_argument("--frames", type=positive_int, default=None, metavar="N", help="play only the first N frames")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing --save file")
    add_rerun_options(parser)
    parser.set_defaults(run=run)


def paced(items: Iterable[T], fps: float) -> Iterator[T]:
    """Yield items no faster than `fps`; when behind, go on at once rather than burst to catch up."""
    period = 1.0 / fps
    due = time.perf_counter()
    for item in items:
        delay = due - time.perf_counter()
        if delay > 0:
            time.sleep(delay)
        yield item
        due = max(due + period, time.perf_counter())


def run(args: argparse.Namespace) -> int:
    config = config_from_args(args)
    check_distinct({"--save": args.save}, {"the input": args.input})
    info, frames = read_frames(args.input, limit=args.frames)
    engine = LaneEngine(config, info)
    started = time.perf_counter()
    with ExitStack() as stack:
        stack.callback(frames.close)
        sink = stack.enter_context(open_rerun_sink(args, engine, spawn_by_default=True))
        results = engine.run(frames)
        for result in results if args.fast else paced(results, info.fps):
            sink.log(result, frame_record(result))
        played_s = time.perf_counter() - started
        keep_serving(sink)
    rate = sink.frames_logged / max(played_s, 1e-9)
    print(f"{sink.frames_logged} frames streamed in {played_s:.1f} s ({rate:.1f} FPS)"
          + (f", recorded to {sink.final_path}" if sink.final_path else ""))
    return 0
