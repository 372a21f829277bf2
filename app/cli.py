"""`lanetrack` command: one subcommand per module in app/commands (installed as lanetrack_cli).

The subcommands (and the library behind them) are imported when the parser is built, not with
this module: a prepare worker process imports the main module again, and needs none of it.
"""

from __future__ import annotations

import argparse
import sys

EXIT_ERROR = 1
EXIT_INTERRUPTED = 130


def build_parser() -> argparse.ArgumentParser:
    from .commands import bench, calibrate, config_cmd, eval, live, process, synth

    parser = argparse.ArgumentParser(
        prog="lanetrack",
        description="Real-time dashcam lane tracking: annotated MP4, telemetry and a live Rerun view.",
    )
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for command in (process, live, bench, synth, eval, calibrate, config_cmd):
        command.add_parser(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    from .errors import USER_ERRORS

    args = build_parser().parse_args(argv)
    try:
        return int(args.run(args) or 0)
    except USER_ERRORS as exc:
        print(f"lanetrack {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_ERROR
    except KeyboardInterrupt:
        print(f"lanetrack {args.command}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
