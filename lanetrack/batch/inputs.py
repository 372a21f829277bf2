"""A batch's inputs: video files, folders (searched recursively), glob patterns and `@list.txt`
files, each a video with its path relative to what named it.

Each video keeps its path relative to what named it (a folder, a glob's fixed prefix, the list
file's folder; a lone file just its name), so two `front.mp4` from different folders land apart
in OUTDIR, and a batch run again from the same arguments finds the same outputs.
"""

from __future__ import annotations

import glob
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from lanetrack.errors import LanetrackError

VIDEO_SUFFIXES = frozenset({
    ".mp4", ".m4v", ".mov", ".mkv", ".avi", ".webm", ".mpg", ".mpeg", ".ts", ".mts", ".m2ts", ".wmv", ".flv",
})


class BatchInputError(LanetrackError, ValueError):
    """An input argument that names no video (the message says which and why)."""


@dataclass(frozen=True)
class VideoInput:
    """One video of a batch: where it is, and its path relative to what named it."""

    path: Path  # absolute, symlinks kept (two links to one file are two videos)
    relative: Path


def _is_video(path: Path) -> bool:
    return path.suffix.lower() in VIDEO_SUFFIXES and not path.name.startswith(".")


def _in_folder(folder: Path, excluded: Path | None) -> list[VideoInput]:
    found = []
    for root, dirs, files in os.walk(folder, followlinks=True):
        here = Path(root)
        # hidden folders and the batch's own output folder (when it sits inside an input) are not inputs
        dirs[:] = sorted(d for d in dirs if not d.startswith(".") and here / d != excluded)
        found += [VideoInput(here / name, (here / name).relative_to(folder))
                  for name in sorted(files) if _is_video(Path(name))]
    return found


def _glob_root(pattern: str) -> Path:
    """The folders of `pattern` before its first wildcard (what matches are relative to)."""
    prefix = []
    for part in Path(pattern).parts:
        if glob.has_magic(part):
            break
        prefix.append(part)
    return Path(*prefix) if prefix else Path(".")


def _expand_one(item: str, excluded: Path | None, base: Path) -> list[VideoInput]:
    if item.startswith("@"):
        listing = Path(item[1:])
        if not (base / listing).is_file():
            raise BatchInputError(f"list file not found: {listing}")
        lines = (base / listing).read_text(encoding="utf-8").splitlines()
        entries = [line.strip() for line in lines if line.strip() and not line.lstrip().startswith("#")]
        # entries are relative to the list's own folder, so a list works from any working directory
        return [video for entry in entries
                for video in _expand_one(entry, excluded, (base / listing).parent)]
    if glob.has_magic(item):
        root = Path(os.path.abspath(base / _glob_root(item)))
        matches = sorted(Path(os.path.abspath(base / match)) for match in glob.glob(item, root_dir=base, recursive=True))
        found = []
        for match in matches:
            if match.is_dir():
                found += [VideoInput(v.path, match.relative_to(root) / v.relative) for v in _in_folder(match, excluded)]
            elif _is_video(match):
                found.append(VideoInput(match, match.relative_to(root)))
        if not found:
            raise BatchInputError(f"no videos match {item}")
        return found
    path = Path(os.path.abspath(base / item))
    if path.is_dir():
        found = _in_folder(path, excluded)
        if not found:
            raise BatchInputError(f"no videos in folder {item} (looked for {', '.join(sorted(VIDEO_SUFFIXES))})")
        return found
    if not path.exists():
        raise BatchInputError(f"input not found: {item}")
    return [VideoInput(path, Path(path.name))]


def expand_inputs(items: Sequence[str], outdir: Path | str | None = None) -> list[VideoInput]:
    """The videos that `items` name, in order, each once. Two videos whose outputs would have the
    same name (same relative folder and stem) are an error: give their common folder instead."""
    excluded = Path(os.path.abspath(outdir)) if outdir is not None else None
    videos: list[VideoInput] = []
    seen: set[Path] = set()
    owners: dict[Path, Path] = {}
    for item in items:
        for video in _expand_one(item, excluded, Path.cwd()):
            if video.path in seen:
                continue
            seen.add(video.path)
            key = video.relative.with_suffix("")
            if key in owners:
                raise BatchInputError(f"{owners[key]} and {video.path} would write the same outputs"
                                      f" ({key}.*): name their common folder instead")
            owners[key] = video.path
            videos.append(video)
    if not videos:
        raise BatchInputError("no input videos")
    return videos
