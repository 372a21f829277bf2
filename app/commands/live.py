"""`lanetrack live`: play a video, stream or camera through the pipeline into the Rerun viewer, in
real time."""

from __future__ import annotations

import argparse
import sys

from lanetrack.engine.session import Session
from lanetrack.io.files import check_distinct
from lanetrack.sources.ffmpeg_input import is_realtime
from lanetrack.sources.files import paced
from lanetrack.text import counted

from ..errors import EXIT_ERROR, UserError
from .common import add_config_options, add_detector_option, config_from_args, fit_warnings_of, positive_int
from .rerun_options import add_rerun_options, rerun_sink_factory
from .source_options import add_source_options, input_file, input_label, source_options


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser(
        "live", help="stream every stage to the Rerun viewer as the video plays",
        description="Opens a Rerun viewer (or serves/connects/records with the flags below) and plays the"
                    " video through the pipeline at its frame rate.",
    )
    add_source_options(parser)
    add_config_options(parser)
    add_detector_option(parser)
    parser.add_argument("--fast", action="store_true", help="as fast as possible, not at the video's frame rate")
    parser.add_argument("--frames", type=positive_int, default=None, metavar="N", help="play only the first N frames")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing --save file")
    add_rerun_options(parser)
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    config = config_from_args(args)
    check_distinct({"--save": args.save}, {"the input": input_file(args.input)})
    options = source_options(args)
    realtime = is_realtime(args.input, options)
    if realtime and args.fast:
        raise UserError("--fast plays a file as fast as it can: it cannot be combined with real time"
                        " (a stream, a camera, stdin or --realtime)")
    label = input_label(args.input)
    open_sink = rerun_sink_factory(args, spawn_by_default=True)
    assert open_sink is not None  # spawn_by_default: a viewer when no other output is asked for
    # in real time one frame at a time: frames prepared ahead would wait in the runner instead
    # of being dropped by the reader when the pipeline falls behind
    session = Session.open(args.input, config, options, limit=args.frames, threads=1 if realtime else None,
                           runner=True, on_event=lambda event: print(f"{label}: {event}", file=sys.stderr, flush=True))
    try:
        sink = open_sink(config, session.pipeline.birdseye)
        session.add(sink)
    except BaseException:
        session.close()
        raise
    info = session.info
    summary = session.run(None if args.fast or realtime else paced(session.frames, info.fps))
    if realtime:
        print(summary.describe_realtime())
    print(f"{counted(summary.frames, 'frame')} streamed in {summary.elapsed_s:.1f} s ({summary.fps:.1f} FPS)"
          + (f", recorded to {sink.final_path}" if sink.final_path else ""))
    for warning in fit_warnings_of(args, config, info.size, summary.frames, summary.measured):
        print(f"lanetrack live: warning: {warning}", file=sys.stderr)
    if summary.lost:
        print(f"lanetrack live: error: {summary.lost}", file=sys.stderr)
        return EXIT_ERROR
    return 0
