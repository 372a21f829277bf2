"""`lanetrack process`: a video, stream or camera in; annotated H.264 MP4 (and optional telemetry) out."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from tqdm import tqdm

from lanetrack.config import X264_PRESETS as PRESETS
from lanetrack.config import LanetrackConfig
from lanetrack.engine.loop import RunSummary, open_input
from lanetrack.engine.loop import run as run_loop
from lanetrack.engine.pipeline import Pipeline
from lanetrack.engine.runner import ParallelRunner
from lanetrack.frame import FrameResult
from lanetrack.io.files import check_distinct
from lanetrack.io.signals import describe, exit_status
from lanetrack.outputs.annotator import LaneAnnotator
from lanetrack.outputs.sinks import AnnotatedVideoSink, Sink, TelemetrySink, TuSimpleSink
from lanetrack.sources.live import EventHandler, SourceOptions, is_realtime, source_name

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
    flags = {"--no-tracking": "tracking.enabled=false"} if args.no_tracking else {}
    if args.preset:
        flags[f"--preset {args.preset}"] = f"output.preset={args.preset}"
    if args.crf is not None:
        flags[f"--crf {args.crf}"] = f"output.crf={args.crf}"
    return config_from_args(args, flags)


class Progress(Sink):
    """A progress bar with the rate, one step a frame."""

    def __init__(self, total: int | None, name: str, quiet: bool) -> None:
        self.total, self.name, self.quiet = total, name, quiet

    def open(self) -> None:
        self.bar = tqdm(total=self.total, unit="frame", desc=self.name, disable=self.quiet or None, file=sys.stderr)

    def write(self, result: FrameResult) -> None:
        self.bar.update()

    def close(self, failure: type[BaseException] | None = None) -> None:
        self.bar.close()


class VideoJob:
    """What `lanetrack process` does to one video: its frames through the pipeline, annotated
    into the MP4 `output` (None: no video and no drawing), and into any `sinks` added before
    `run` (they close in reverse order, the first added last, and the MP4 first). The source is
    a file, or a live source read as `source_options` say, its events going to `on_event`."""

    def __init__(self, source: str | Path, output: Path | None, config: LanetrackConfig, *,
                 frames: int | None = None, threads: int = PROCESS_THREADS, overwrite: bool = False,
                 source_options: SourceOptions | None = None, on_event: EventHandler | None = None) -> None:
        self.info, self.frames = open_input(str(source), config, source_options, limit=frames, on_event=on_event)
        try:
            self.pipeline = Pipeline(config, self.info)
            self.annotator = LaneAnnotator(config, self.pipeline.birdseye)
            self.threads = threads
            # sinks claim their targets when built, so a refused output fails before anything starts
            self.video = None if output is None else AnnotatedVideoSink(
                output, self.info, codec=config.output.codec, preset=config.output.preset, crf=config.output.crf,
                overwrite=overwrite)
        except BaseException:
            self.frames.close()  # `run` closes it once it runs
            raise
        self.sinks: list[Sink] = []

    def run(self) -> RunSummary:
        with ParallelRunner(self.pipeline, self.threads) as runner:
            return run_loop(self.frames, runner, [*self.sinks, *([self.video] if self.video else [])],
                            annotator=self.annotator if self.video else None)

    def files(self) -> list[Path]:
        """The files written (or kept after an interruption), the MP4 first."""
        sinks = [*([self.video] if self.video else []), *reversed(self.sinks)]
        return [path for sink in sinks if (path := getattr(sink, "final_path", None)) is not None]


def run(args: argparse.Namespace) -> int:
    config = effective_config(args)
    if args.no_video and args.output:
        raise UserError("--no-video writes no MP4: leave out -o/--output")
    output = None if args.no_video else args.output or config.output.directory / f"{source_name(args.input)}_lanes.mp4"
    check_distinct({"-o": output, "--telemetry": args.telemetry, "--tusimple": args.tusimple, "--save": args.save},
                   {"the input": input_file(args.input)})
    label, options = input_label(args.input), source_options(args)
    open_rerun_sink = rerun_sink_factory(args)
    job = VideoJob(args.input, output, config, frames=args.frames, threads=args.threads, overwrite=args.overwrite,
                   source_options=options, on_event=lambda event: tqdm.write(f"{label}: {event}", file=sys.stderr))
    # the Rerun sink closes last, so the files are finished before a --serve stream is held open
    if open_rerun_sink is not None:
        job.sinks.append(open_rerun_sink(config, job.annotator))
    if args.tusimple:
        job.sinks.append(TuSimpleSink(args.tusimple, label, overwrite=args.overwrite))
    if args.telemetry:
        job.sinks.append(TelemetrySink(args.telemetry, overwrite=args.overwrite))
    total = job.info.frame_count if args.frames is None else min(args.frames, job.info.frame_count or args.frames)
    job.sinks.append(Progress(total, label, args.quiet))
    try:
        summary = job.run()
    except KeyboardInterrupt as exc:
        # the sinks have seen the interrupt: each kept what it had under a .partial name
        kept = job.files()
        held = f"{job.video.frames_written} frames kept in" if job.video else "kept"
        where = f"{held} {', '.join(map(str, kept))}" if kept else "nothing written"
        print(f"lanetrack process: {describe(exc)}: {where}", file=sys.stderr)
        return exit_status(exc)
    if is_realtime(args.input, options):
        print(summary.describe_realtime())
    print(summary.describe())
    for warning in fit_warnings_of(args, config, job.info.size, summary.frames, summary.measured):
        print(f"lanetrack process: warning: {warning}", file=sys.stderr)
    if (loss := job.frames.loss_report()) is not None:
        print(f"lanetrack process: warning: {loss}", file=sys.stderr)
    if written := job.files():
        print("wrote " + ", ".join(str(path) for path in written))
    if summary.lost:
        print(f"lanetrack process: error: {summary.lost}", file=sys.stderr)
        return EXIT_ERROR
    return 0
