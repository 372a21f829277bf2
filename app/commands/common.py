"""Options shared by several subcommands."""

from __future__ import annotations

import argparse
from pathlib import Path

from lanetrack.config import DEFAULT_PRESET, SAMPLE_VIDEO, LanetrackConfig, load_config, preset_names
from lanetrack.engine.detectors import DETECTORS


def add_config_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", default=None, metavar="PRESET_OR_FILE",
                        help=f"a preset ({', '.join(preset_names())}; default {DEFAULT_PRESET}) or a TOML file")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.KEY=VALUE",
                        help="override one config value, e.g. --set search.margin=80 (repeatable)")


def add_detector_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--detector", choices=tuple(DETECTORS), default=None,
                        help="tracker (default): sliding windows, look-ahead and the Kalman tracker; hough:"
                             " straight Hough lines, smoothed (quick, for a camera without a good preset)")


def fit_warnings_of(args: argparse.Namespace, config: LanetrackConfig, size: tuple[int, int], frames: int,
                    measured: int) -> list[str]:
    """The preset-does-not-fit warnings of a run on a video file (lanetrack.setup.camera_setup)."""
    from lanetrack.setup.camera_setup import fit_warnings

    return fit_warnings(config, size, frames, measured, args.input)


def add_input_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("input", nargs="?", type=Path, default=SAMPLE_VIDEO,
                        help="video file (any format ffmpeg reads; default: the embedded sample)")


def config_from_args(args: argparse.Namespace, flags: dict[str, str] | None = None) -> LanetrackConfig:
    """The --config preset with the --set overrides, then `flags`: a flag as typed ("--crf 99") ->
    the `section.key=value` it stands for (errors name the flag)."""
    flags = dict(flags or {})
    if getattr(args, "detector", None):  # the commands that run a detector have --detector
        flags[f"--detector {args.detector}"] = f"detector={args.detector}"
    return load_config(args.config, args.overrides, flags)


def positive_int(text: str) -> int:
    """An argparse type: a whole number of at least 1 (a count of frames, cores, repeats)."""
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a whole number of at least 1, got {text!r}")
    return value


def add_threads_option(parser: argparse.ArgumentParser, *, default: int | None = None, why: str = "") -> None:
    shown = "the usable cores" if default is None else str(default)
    parser.add_argument("--threads", type=positive_int, default=default, metavar="N",
                        help=f"cores the pipeline runs on: this thread tracks and draws, N-1 worker"
                             f" processes prepare frames (default {shown}{why}; 1 runs one frame at a time)")
