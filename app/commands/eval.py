"""`lanetrack eval`: score telemetry (or a fresh tracker run on a video) against ground truth."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from lanetrack.engine.session import track
from lanetrack.io.files import check_target, write_text_output
from lanetrack.outputs.telemetry_files import read_telemetry
from lanetrack.tools.evaluate import common_frames, evaluate, format_report, frame_mismatch

from ..errors import UserError
from .common import add_config_options, config_from_args


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser("eval", help="score telemetry against ground truth")
    parser.add_argument("video", nargs="?", type=Path, default=None,
                        help="run the tracker on this video first (instead of --telemetry)")
    parser.add_argument("--truth", type=Path, required=True, metavar="GT.jsonl", help="ground truth")
    parser.add_argument("--telemetry", type=Path, default=None, metavar="T.jsonl", help="telemetry to score")
    parser.add_argument("--common-frames", action="store_true",
                        help="score only the frames both files have, when their lengths differ (default: refuse)")
    parser.add_argument("--json", type=Path, default=None, metavar="OUT.json", help="also write the report")
    add_config_options(parser)
    parser.set_defaults(run=run)


def _records(path: Path) -> list[dict]:
    if not path.is_file():
        raise UserError(f"file not found: {path}")
    try:
        return read_telemetry(path)  # JSON Lines or Parquet
    except ValueError as exc:
        raise UserError(str(exc)) from None


def run(args: argparse.Namespace) -> int:
    if (args.video is None) == (args.telemetry is None):
        raise UserError("give either a VIDEO to track or --telemetry FILE (not both)")
    if args.json is not None:
        check_target(args.json, overwrite=True)
    truth = _records(args.truth)
    if not truth:
        raise UserError(f"{args.truth}: no records")
    if args.telemetry is not None:
        telemetry = _records(args.telemetry)
    else:
        telemetry = [result.record.to_dict() for result in track(args.video, config_from_args(args), threads=None)]
    if (mismatch := frame_mismatch(truth, telemetry)) is not None:
        if not args.common_frames:
            raise UserError(f"{mismatch}: are they of the same video? (--common-frames scores only those)")
        truth, telemetry = common_frames(truth, telemetry), common_frames(telemetry, truth)
        if not truth:
            raise UserError(f"{mismatch}: nothing to score")
        print(f"WARNING: {mismatch}; scoring only the {len(truth)} common frames", file=sys.stderr)
    report = evaluate(truth, telemetry)
    print(format_report(report))
    if args.json is not None:
        # a report is rewritten freely, but never left half-written
        write_text_output(args.json, json.dumps(report.to_dict(), indent=2, allow_nan=False) + "\n", overwrite=True)
    return 0
