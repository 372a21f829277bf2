"""Output files that take their final name only when complete.

Writers put their bytes in a hidden temporary file next to the target and rename it at the end
(atomic on one filesystem), so a crash or a bad input never leaves a half file under the name a
user or a script is waiting for.
"""

from __future__ import annotations

import os
from pathlib import Path


class OutputExistsError(FileExistsError):
    """The target exists and overwriting was not asked for."""


def check_target(path: Path, overwrite: bool) -> None:
    if path.exists() and not overwrite:
        raise OutputExistsError(f"output exists: {path} (use --overwrite to replace it)")


def temporary_path(path: Path) -> Path:
    """Hidden sibling of `path`, unique to this process."""
    return path.with_name(f".{path.stem}.{os.getpid()}.tmp{path.suffix}")


def partial_path(path: Path) -> Path:
    """Where an interrupted run leaves its (usable) partial output: `name.partial.ext`."""
    return path.with_name(f"{path.stem}.partial{path.suffix}")


def finish(tmp: Path, path: Path, exc_type: type[BaseException] | None, produced: int) -> Path | None:
    """Give a finished temporary file its name: final on success, `.partial` after Ctrl+C (if
    anything was produced), deleted otherwise. Returns where the output now is, if anywhere."""
    if exc_type is None:
        os.replace(tmp, path)
        return path
    if exc_type is KeyboardInterrupt and produced:
        target = partial_path(path)
        os.replace(tmp, target)
        return target
    tmp.unlink(missing_ok=True)
    return None


def write_text_output(path: Path, text: str, *, overwrite: bool) -> None:
    """Write a small text output (JSON report, calibration) the same way: checked, written to
    the temporary file, renamed when complete; a failed write leaves nothing."""
    check_target(path, overwrite)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = temporary_path(path)
    try:
        tmp.write_text(text, encoding="utf-8")
    except BaseException as exc:
        finish(tmp, path, type(exc), 0)
        raise
    finish(tmp, path, None, 1)
