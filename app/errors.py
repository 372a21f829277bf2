"""Errors the user can fix, shown as one line without a traceback."""

from __future__ import annotations

from lanetrack.camera import CalibrationError
from lanetrack.config import ConfigError
from lanetrack.outputs import OutputError, OutputExistsError
from lanetrack.rerun_settings import RerunError
from lanetrack.video import VideoError
from lanetrack.workers import WorkerError


class UserError(Exception):
    """Bad input or a request that cannot be met; the message says what and how to fix it."""


# Library errors whose messages are already written for the user (a prepare worker that died, of
# memory say, is not the user's doing, but one line says it better than a traceback).
USER_ERRORS = (UserError, ConfigError, CalibrationError, VideoError, OutputError, OutputExistsError, RerunError,
               WorkerError)
