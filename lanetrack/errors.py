"""The base of the library's errors: what a caller catches to tell bad input from a bug.

Every error lanetrack raises on purpose derives from `LanetrackError`, and its message is written
for the user (one line, naming the input, the key or the file and what to do). Each subclass also
keeps the built-in base that says its kind (`ValueError` for bad input, `RuntimeError` for a
failed run, `FileExistsError` for a refused target), so code that catches those still does.
This module sits at the bottom of the package: it imports nothing.
"""

from __future__ import annotations


class LanetrackError(Exception):
    """An error of lanetrack's own, with a message meant for the user."""
