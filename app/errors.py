"""Errors the user can fix, shown as one line without a traceback."""

from __future__ import annotations

from lanetrack.config import ConfigError
from lanetrack.engine.workers import WorkerError
from lanetrack.geometry.camera import CalibrationError
from lanetrack.io.files import OutputError, OutputExistsError
from lanetrack.io.video import VideoError
from lanetrack.outputs.rerun_settings import RerunError


class UserError(Exception):
    """Bad input or a request that cannot be met; the message says what and how to fix it."""


# Library errors whose messages are already written for the user (a prepare worker that died, of
# memory say, is not the user's doing, but one line says it better than a traceback).
USER_ERRORS = (UserError, ConfigError, CalibrationError, VideoError, OutputError, OutputExistsError, RerunError,
               WorkerError)
