"""`lanetrack process`: a video, stream or camera in; annotated H.264 MP4 (and optional telemetry) out."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from tqdm import tqdm

from lanetrack.config import X264_PRESETS as PRESETS
from lanetrack.config import LanetrackConfig
from lanetrack.engine.session import VideoJob
from lanetrack.io.files import check_distinct
from lanetrack.io.signals import describe, exit_status
from lanetrack.outputs.sinks import Progress, TuSimpleSink
from lanetrack.sources.ffmpeg_input import is_realtime, source_name
from lanetrack.text import counted

from ..errors import EXIT_ERROR, UserError
from .common import (
    add_config_options,
    add_detector_option,
    add_threads_option,
    config_from_args,
    fit_warnings_of,
    positive_int,
)
from .rerun_options import add_rerun_options, rerun_sink_factory
from .source_options import add_source_options, input_file, input_label, source_options

# Writing H.264 keeps a 2-core machine busy; overlapping the stages on top of it only competes
# (measured on the real clip: 0.81x the no-processing copy at 1 thread, 0.73x at 2).
PROCESS_THREADS = 1


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser("process", help="annotate a video: lane overlay, HUD, mini-map")
    add_source_options(parser)
    parser.add_argument("-o", "--output", type=Path, default=None,
                        help="annotated MP4 (default: out/<input name>_lanes.mp4)")
    parser.add_argument("--no-video", action="store_true",
                        help="no MP4 and no drawing: telemetry (and Rerun) only")
    add_config_options(parser)
    add_detector_option(parser)
    parser.add_argument("--telemetry", type=Path, default=None, metavar="FILE",
                        help="write one record per frame: JSON Lines, or Parquet when FILE ends in .parquet")
    parser.add_argument("--tusimple", type=Path, default=None, metavar="FILE.json",
                        help="also write predictions in the TuSimple lane benchmark format (one line per frame)")
    parser.add_argument("--no-tracking", action="store_true",
                        help="raw per-frame detector: no Kalman filter, look-ahead or sanity checks")
    parser.add_argument("--preset", choices=PRESETS, default=None, help="x264 preset (default from config)")
    parser.add_argument("--crf", type=int, default=None, help="x264 quality, 0-51 (default from config)")
    parser.add_argument("--frames", type=positive_int, default=None, metavar="N",
                        help="process only the first N frames")
    parser.add_argument("--hud-fps", action="store_true",
                        help="draw the machine's momentary processing FPS in the HUD (off: two runs of the same"
                             " input and settings give the same MP4, byte for byte)")
    parser.add_argument("--overwrite", action="store_true", help="replace existing output files")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    add_threads_option(parser, default=PROCESS_THREADS, why=": the encoder keeps the cores busy")
    add_rerun_options(parser)
    parser.set_defaults(run=run)


def effective_config(args: argparse.Namespace) -> LanetrackConfig:
    flags = {"--no-tracking": "tracking.enabled=false"} if args.no_tracking else {}
    if args.hud_fps:
        flags["--hud-fps"] = "overlay.hud_fps=true"
    if args.preset:
        flags[f"--preset {args.preset}"] = f"output.preset={args.preset}"
    if args.crf is not None:
        flags[f"--crf {args.crf}"] = f"output.crf={args.crf}"
    return config_from_args(args, flags)


def run(args: argparse.Namespace) -> int:
    config = effective_config(args)
    if args.no_video and args.output:
        raise UserError("--no-video writes no MP4: leave out -o/--output")
    output = None if args.no_video else args.output or config.output.directory / f"{source_name(args.input)}_lanes.mp4"
    check_distinct({"-o": output, "--telemetry": args.telemetry, "--tusimple": args.tusimple, "--save": args.save},
                   {"the input": input_file(args.input)})
    label, options = input_label(args.input), source_options(args)
    open_rerun_sink = rerun_sink_factory(args)
    job = VideoJob(args.input, config, video=output, telemetry=args.telemetry, frames=args.frames,
                   overwrite=args.overwrite)
    session = job.open(threads=args.threads, runner=True, source_options=options,
                       on_event=lambda event: tqdm.write(f"{label}: {event}", file=sys.stderr))
    info = session.info
    total = info.frame_count if args.frames is None else min(args.frames, info.frame_count or args.frames)
    try:
        video = job.video_sink(info)  # claimed first: a refused MP4 is the first error
        # the Rerun sink closes last, so the files are finished before a --serve stream is held open;
        # the MP4 closes first
        session.add(
            None if open_rerun_sink is None else open_rerun_sink(config, session.pipeline.birdseye, overlay=video is not None),
            None if args.tusimple is None else TuSimpleSink(args.tusimple, label, overwrite=args.overwrite),
            job.telemetry_sink(),
            Progress(bar=lambda: tqdm(total=total, unit="frame", desc=label, disable=args.quiet or None, file=sys.stderr)),
            video,
        )
    except BaseException:
        session.close()
        raise
    try:
        summary = session.run()
    except KeyboardInterrupt as exc:
        # the sinks have seen the interrupt: each kept what it had under a .partial name
        kept = session.files()
        held = f"{counted(video.frames_written, 'frame')} kept in" if video else "kept"
        where = f"{held} {', '.join(map(str, kept))}" if kept else "nothing written"
        print(f"lanetrack process: {describe(exc)}: {where}", file=sys.stderr)
        return exit_status(exc)
    if is_realtime(args.input, options):
        print(summary.describe_realtime())
    print(summary.describe())
    for warning in fit_warnings_of(args, config, info.size, summary.frames, summary.measured):
        print(f"lanetrack process: warning: {warning}", file=sys.stderr)
    if (loss := session.loss_report()) is not None:
        print(f"lanetrack process: warning: {loss}", file=sys.stderr)
    if written := session.files():
        print("wrote " + ", ".join(str(path) for path in written))
    if summary.lost:
        print(f"lanetrack process: error: {summary.lost}", file=sys.stderr)
        return EXIT_ERROR
    return 0
