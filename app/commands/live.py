"""`lanetrack live`: play a video through the pipeline into the Rerun viewer, in real time."""

from __future__ import annotations

import argparse
import time
from collections.abc import Iterable, Iterator
from contextlib import closing
from typing import TypeVar

from .common import add_config_options, add_input_argument, config_from_args, positive_int
from .rerun_options import add_rerun_options, open_rerun_sink
from lanetrack.loop import run as run_loop
from lanetrack.outputs import check_distinct
from lanetrack.overlay import LaneAnnotator
from lanetrack.pipeline import Pipeline
from lanetrack.runner import ParallelRunner
from lanetrack.sources import video_frames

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
    info, frames = video_frames(args.input, limit=args.frames)
    pipeline = Pipeline(config, info)
    annotator = LaneAnnotator(config, pipeline.birdseye)
    sink = open_rerun_sink(args, config, annotator, spawn_by_default=True)
    with closing(frames), ParallelRunner(pipeline) as runner:  # `paced` does not close what it paces
        summary = run_loop(frames if args.fast else paced(frames, info.fps), runner, [sink], annotator=annotator)
    print(f"{summary.frames} frames streamed in {summary.elapsed_s:.1f} s ({summary.fps:.1f} FPS)"
          + (f", recorded to {sink.final_path}" if sink.final_path else ""))
    return 0
