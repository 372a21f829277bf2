"""`lanetrack report`: a video's telemetry (JSON Lines or Parquet) as one self-contained HTML page."""

from __future__ import annotations

import argparse
from pathlib import Path

from lanetrack.io.files import check_distinct
from lanetrack.outputs.report.video import annotated_video, report_path, write_video_report

from ..errors import UserError


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser(
        "report", help="a page of a run: plots over time, events, frames at the events",
        description="Write one HTML file (it opens offline: plots and images are inside) of a run's telemetry:"
                    " offset, lane width, curvature and confidence over time, where the lane was measured,"
                    " predicted or lost, departure warnings and lane changes, and thumbnails of the annotated"
                    " MP4 at those events.")
    parser.add_argument("telemetry", type=Path, metavar="TELEMETRY", help="telemetry file (.jsonl or .parquet)")
    parser.add_argument("-o", "--output", type=Path, default=None,
                        help="HTML file to write (default: TELEMETRY's name with .report.html; replaced if there)")
    parser.add_argument("--video", type=Path, default=None, metavar="ANNOTATED.mp4",
                        help="the run's annotated MP4, for the thumbnails (default: NAME_lanes.mp4 beside"
                             " TELEMETRY, if there)")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    if not args.telemetry.is_file():
        raise UserError(f"telemetry not found: {args.telemetry}")
    if args.video is not None and not args.video.is_file():
        raise UserError(f"video not found: {args.video}")
    video = args.video or annotated_video(args.telemetry)
    output = args.output or report_path(args.telemetry)
    check_distinct({"-o": output}, {"the telemetry": args.telemetry, "the video (--video)": video})
    try:
        written = write_video_report(args.telemetry, output, video=video)
    except ValueError as exc:  # not telemetry, or none of it
        raise UserError(str(exc)) from None
    print(f"wrote {written}")
    return 0
