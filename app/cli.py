"""`lanetrack` command: one subcommand per module in app/commands (installed as lanetrack_cli).

The subcommands (and the library behind them) are imported when the parser is built, not with
this module: a prepare worker process imports the main module again, and needs none of it. A
command line naming a command builds that command's parser alone, so a light command (`report`,
`config`) does not pay the imports of the others (the tracker's filterpy and SciPy: seconds on
a loaded machine); anything else (`--help`, `--version`, a mistyped name) builds them all.

Signal policy (every command): SIGINT, SIGTERM and SIGHUP stop the run the same way, from the
first line of `main` on (imports included): the sinks keep what they wrote as `NAME.partial.*`,
one line says so, and the exit status is 128 + the signal (130, 143, 129).
"""

from __future__ import annotations

import argparse
import logging
import sys
from importlib import import_module
from importlib.metadata import version
from typing import NoReturn

from lanetrack.errors import LanetrackError
from lanetrack.io.signals import describe, exit_status, stop_on_signals

from .errors import EXIT_ERROR


class Parser(argparse.ArgumentParser):
    """argparse's parser, its usage errors one line (`lanetrack process: error: ...`) instead of
    the usage block and then the error; each subcommand's parser is one too."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


# the commands in the order `--help` lists them -> their modules in app/commands
COMMANDS = {name: name for name in ("process", "batch", "report", "live", "bench", "setup", "synth", "eval",
                                    "calibrate")} | {"config": "config_cmd"}


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The parser of every command, or of `command` alone when it names one."""
    parser = Parser(
        prog="lanetrack",
        description="Real-time dashcam lane tracking: annotated MP4, telemetry and a live Rerun view.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {version('lanetrack')}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in [command] if command in COMMANDS else COMMANDS:
        import_module(f"{__package__}.commands.{COMMANDS[name]}").add_parser(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    with stop_on_signals():
        name = "lanetrack"
        try:
            argv = sys.argv[1:] if argv is None else argv
            args = build_parser(argv[0] if argv else None).parse_args(argv)
            name = f"lanetrack {args.command}"
            return _run(args, name)
        except KeyboardInterrupt as exc:  # start-up, or a command without its own summary
            _say(f"{name}: {describe(exc)}")
            return exit_status(exc)
        except BrokenPipeError:  # the reader of our output went away (`| head`)
            return EXIT_ERROR


def _run(args: argparse.Namespace, name: str) -> int:
    # the library's warnings (e.g. a killed run's leftovers removed) are lines like the errors
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter(f"{name}: warning: %(message)s"))
    library = logging.getLogger("lanetrack")
    library.addHandler(handler)
    try:
        return int(args.run(args) or 0)
    except LanetrackError as exc:
        _say(f"{name}: error: {exc}")
        return EXIT_ERROR
    finally:
        library.removeHandler(handler)


def _say(line: str) -> None:
    try:
        print(line, file=sys.stderr, flush=True)
    except OSError:
        pass  # the terminal is gone (SIGHUP)


if __name__ == "__main__":
    sys.exit(main())
