"""`lanetrack bench`: processing-only FPS per stage, memory, and (optionally) end-to-end ratios."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from lanetrack.config import LanetrackConfig
from lanetrack.engine.session import VideoJob
from lanetrack.io.files import check_target, write_text_output
from lanetrack.io.video import probe
from lanetrack.tools.bench import DEFAULT_FRAMES, DEFAULT_REPEAT, ProcessRunner, format_table, run_bench

from . import process
from .common import (
    add_config_options,
    add_input_argument,
    add_threads_option,
    config_from_args,
    positive_int,
)


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser("bench", help="headless benchmark: per-stage ms, FPS, memory, machine")
    add_input_argument(parser)
    parser.add_argument("--frames", type=positive_int, default=DEFAULT_FRAMES,
                        help=f"decode the first N frames into memory (default {DEFAULT_FRAMES})")
    parser.add_argument("--repeat", type=positive_int, default=DEFAULT_REPEAT,
                        help=f"run the pipeline over them K times (default {DEFAULT_REPEAT})")
    # what `process` runs on: on a loaded 2-core machine the parallel runner was slower than one
    # core in every run, so the default figure is the one a user gets; --threads N measures N
    add_threads_option(parser, default=process.PROCESS_THREADS, why=", as process")
    parser.add_argument("--json", type=Path, default=None, metavar="FILE", help="also write the results as JSON")
    add_config_options(parser)
    parser.add_argument("--end-to-end", action="store_true",
                        help="also time decode only, a no-processing decode-to-encode copy and `process`")
    parser.add_argument("--rerun", action="store_true",
                        help="also time streaming the frames to a Rerun recording (CPU per frame, KiB per frame)")
    parser.set_defaults(run=run)


def process_runner(args: argparse.Namespace, config: LanetrackConfig) -> ProcessRunner:
    """`lanetrack process`'s own work (its `VideoJob` and session, the MP4 alone) on the bench's
    input, frames and config, in this process: the real code path, without interpreter start-up
    in the timing."""

    def run_process(output: Path) -> None:
        job = VideoJob(args.input, config, video=output, frames=args.frames, overwrite=True)
        session = job.open(threads=args.threads, runner=True)
        session.add(job.video_sink(session.info))
        session.run()

    return run_process


def run(args: argparse.Namespace) -> int:
    config = config_from_args(args)
    probe(args.input)  # a missing or unreadable input fails before the banner, not after it
    if args.json:
        check_target(args.json, overwrite=True)  # before minutes of benchmarking, not after
    print(f"benchmarking {args.input}: up to {args.frames} frames x {args.repeat} repeats"
          + (", then end to end" if args.end_to_end else "") + (", then Rerun logging" if args.rerun else ""),
          file=sys.stderr)
    result = run_bench(args.input, config, frames=args.frames, repeat=args.repeat, threads=args.threads,
                       process=process_runner(args, config) if args.end_to_end else None, rerun=args.rerun)
    print(format_table(result))
    if args.json:
        write_text_output(args.json, result.to_json() + "\n", overwrite=True)  # rewritten freely, never half
        print(f"wrote {args.json}")
    return 0
