"""`lanetrack process`: video in, annotated H.264 MP4 (and optional telemetry) out."""

from __future__ import annotations

import argparse
import sys
import time
from contextlib import ExitStack, nullcontext
from pathlib import Path

from tqdm import tqdm

from .common import (
    add_config_options,
    add_input_argument,
    add_threads_option,
    config_from_args,
    positive_int,
)
from .rerun_options import add_rerun_options, keep_serving, open_rerun_sink
from lanetrack.config import LanetrackConfig
from lanetrack.engine import LaneEngine
from lanetrack.evaluate import tusimple_record
from lanetrack.outputs import check_distinct
from lanetrack.signals import describe, exit_status
from lanetrack.telemetry import TelemetryWriter, frame_record
from lanetrack.video import VideoSink, read_frames

PRESETS = ("ultrafast", "superfast", "veryfast", "faster", "fast", "medium", "slow", "slower", "veryslow")


# Writing H.264 keeps a 2-core machine busy; overlapping the stages on top of it only competes
# (measured on the real clip: 0.81x the no-processing copy at 1 thread, 0.73x at 2).
PROCESS_THREADS = 1


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser("process", help="annotate a video: lane overlay, HUD, mini-map")
    add_input_argument(parser)
    parser.add_argument("-o", "--output", type=Path, default=None,
                        help="annotated MP4 (default: out/<input name>_lanes.mp4)")
    add_config_options(parser)
    parser.add_argument("--telemetry", type=Path, default=None, metavar="FILE.jsonl",
                        help="write one JSON object per frame")
    parser.add_argument("--tusimple", type=Path, default=None, metavar="FILE.json",
                        help="also write predictions in the TuSimple lane benchmark format (one line per frame)")
    parser.add_argument("--no-tracking", action="store_true",
                        help="raw per-frame detector: no Kalman filter, look-ahead or sanity checks")
    parser.add_argument("--preset", choices=PRESETS, default=None, help="x264 preset (default from config)")
    parser.add_argument("--crf", type=int, default=None, help="x264 quality, 0-51 (default from config)")
    parser.add_argument("--frames", type=positive_int, default=None, metavar="N",
                        help="process only the first N frames")
    parser.add_argument("--overwrite", action="store_true", help="replace existing output files")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    add_threads_option(parser, default=PROCESS_THREADS, why=": the encoder keeps the cores busy")
    add_rerun_options(parser)
    parser.set_defaults(run=run)


def effective_config(args: argparse.Namespace) -> LanetrackConfig:
    extra = ["tracking.enabled=false"] if args.no_tracking else []
    if args.preset:
        extra.append(f"output.preset={args.preset}")
    if args.crf is not None:
        extra.append(f"output.crf={args.crf}")
    return config_from_args(args, extra)


def run(args: argparse.Namespace) -> int:
    config = effective_config(args)
    output = args.output or config.output.directory / f"{args.input.stem}_lanes.mp4"
    check_distinct({"-o": output, "--telemetry": args.telemetry, "--tusimple": args.tusimple, "--save": args.save},
                   {"the input": args.input})
    info, frames = read_frames(args.input, limit=args.frames)
    engine = LaneEngine(config, info, threads=args.threads)
    total = info.frame_count if args.frames is None else min(args.frames, info.frame_count or args.frames)
    processed = detected = 0
    work_ms = 0.0
    # writers check their targets when built, so a refused output fails before anything starts
    sink = VideoSink(output, info, codec=config.output.codec, preset=config.output.preset,
                     crf=config.output.crf, overwrite=args.overwrite)
    telemetry = TelemetryWriter(args.telemetry, overwrite=args.overwrite) if args.telemetry else None
    tusimple = TelemetryWriter(args.tusimple, overwrite=args.overwrite) if args.tusimple else None
    started = time.perf_counter()
    rerun = None
    try:
        with ExitStack() as streaming:
            rerun = streaming.enter_context(open_rerun_sink(args, engine) or nullcontext())
            with ExitStack() as stack:  # the files are finished before a --serve stream is held open
                stack.callback(frames.close)
                for writer in (sink, telemetry, tusimple):
                    if writer is not None:
                        stack.enter_context(writer)
                progress = stack.enter_context(tqdm(
                    total=total, unit="frame", desc=args.input.name, disable=args.quiet or None, file=sys.stderr,
                ))
                for result in engine.run(frames):
                    sink.write(result.annotated)
                    record = frame_record(result)
                    frame_ms = sum(result.timings_ms.values())
                    if telemetry is not None:
                        telemetry.write(record)
                    if tusimple is not None:
                        tusimple.write(tusimple_record(record, f"{args.input.name}#{result.index}",
                                                       frame_ms, record["rows"]))
                    if rerun is not None:
                        rerun.log(result, record)
                    processed += 1
                    detected += result.lane.detected
                    work_ms += frame_ms
                    progress.update()
            wall = time.perf_counter() - started
            if rerun is not None:
                keep_serving(rerun)
    except KeyboardInterrupt as exc:
        # the sinks have seen the interrupt: each kept what it had under a .partial name
        kept = [str(w.final_path) for w in (sink, telemetry, tusimple, rerun) if w is not None and w.final_path]
        where = f"{sink.frames_written} frames kept in {', '.join(kept)}" if kept else "nothing written"
        print(f"lanetrack process: {describe(exc)}: {where}", file=sys.stderr)
        return exit_status(exc)
    print(f"{processed} frames, lanes found on {detected} ({100 * detected / max(processed, 1):.1f}%),"
          f" {processed / wall:.1f} FPS end-to-end, {work_ms / max(processed, 1):.1f} ms of pipeline work"
          " a frame")
    if (loss := frames.loss_report()) is not None:
        print(f"lanetrack process: warning: {loss}", file=sys.stderr)
    written = [sink.final_path] + [w.final_path for w in (telemetry, tusimple, rerun) if w is not None]
    print("wrote " + ", ".join(str(path) for path in written))
    return 0
