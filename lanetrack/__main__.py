"""`python -m lanetrack` runs the command-line application."""

import sys

from app.cli import main

if __name__ == "__main__":
    sys.exit(main())
