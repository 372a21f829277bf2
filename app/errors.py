"""The command line's errors and exit codes: what the user can fix is one line, never a traceback.

`lanetrack.errors.LanetrackError` is the base of every error the library raises with a message
written for the user; `UserError` is the command line's own (bad arguments, a request that cannot
be met). `lanetrack_cli.cli` catches that one base, prints its message and exits with EXIT_ERROR.
"""

from __future__ import annotations

from lanetrack.errors import LanetrackError

EXIT_ERROR = 1  # an error the message explains (signals exit with 128 + the signal instead)


class UserError(LanetrackError):
    """Bad input or a request that cannot be met; the message says what and how to fix it."""
