"""Options shared by several subcommands."""

from __future__ import annotations

import argparse
from pathlib import Path

from lanetrack.config import DEFAULT_CONFIG, PROJECT_ROOT, LanetrackConfig, load_config

DEFAULT_INPUT = PROJECT_ROOT / "sample_videos" / "sample.mp4"


def add_config_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", type=Path, default=None,
                        help=f"TOML preset (default: {DEFAULT_CONFIG.relative_to(PROJECT_ROOT)})")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.KEY=VALUE",
                        help="override one config value, e.g. --set search.margin=80 (repeatable)")


def add_input_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("input", nargs="?", type=Path, default=DEFAULT_INPUT,
                        help="video file (any format ffmpeg reads; default: the embedded sample)")


def config_from_args(args: argparse.Namespace, extra: list[str] | None = None) -> LanetrackConfig:
    return load_config(args.config, [*args.overrides, *(extra or [])])
