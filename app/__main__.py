"""`python -m lanetrack_cli` runs the command-line application."""

import sys

from lanetrack_cli.cli import main

if __name__ == "__main__":
    sys.exit(main())
