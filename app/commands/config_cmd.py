"""`lanetrack config show`: print the effective configuration as TOML."""

from __future__ import annotations

import argparse

from lanetrack.config import config_to_toml

from .common import add_config_options, config_from_args


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser("config", help="show the effective configuration")
    actions = parser.add_subparsers(dest="action", metavar="ACTION", required=True)
    show = actions.add_parser("show", help="print the config after the preset and --set overrides")
    add_config_options(show)
    show.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    print(config_to_toml(config_from_args(args)), end="")
    return 0
