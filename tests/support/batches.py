"""What the batch tests share: small generated clips, the rows of a batch summary, and the
processes a batch started (its workers, its Ray node) found by name among its descendants, so
that a test signals only processes of its own batch."""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from pathlib import Path

import psutil

from lanetrack.config import load_config
from lanetrack.synth.renderer import render_clip
from lanetrack.synth.scenarios import scenario

SIZE = (160, 90)  # the Udacity preset scaled down: the batch machinery, not the tracker, is under test
WAIT_TIMEOUT_S = 120.0  # generous: the waits end as soon as the point is reached
POLL_S = 0.02


def render_small(path: Path, seed: int, duration_s: float = 0.5) -> None:
    """A small clip of the easy straight scene at `path` (25 fps), without its ground truth."""
    scene = scenario("easy_straight", size=SIZE, duration_s=duration_s, seed=seed)
    render_clip(scene, load_config(), path, path.with_suffix(".truth.jsonl"))
    path.with_suffix(".truth.jsonl").unlink()


def summary_rows(outdir: Path) -> dict[str, dict]:
    """The rows of OUTDIR's summary.json by the video's name (its path relative to what named it)."""
    return {row["name"]: row for row in json.loads((outdir / "summary.json").read_text())["videos"]}


def descendants(pid: int, title: str) -> list[psutil.Process]:
    """The processes under `pid` whose name or first argument starts with `title` (Ray names a
    worker by the task it runs: 'ray::video_task'; an idle one 'ray::IDLE')."""
    found = []
    for process in psutil.Process(pid).children(recursive=True):
        try:
            names = [process.name(), *process.cmdline()[:1]]
        except psutil.Error:  # it ended while we looked
            continue
        if any(name.startswith(title) for name in names):
            found.append(process)
    return found


def wait_until(condition: Callable[[], object], what: str, timeout_s: float = WAIT_TIMEOUT_S) -> object:
    """Until `condition()` is true (returned), or fail naming `what` after `timeout_s`."""
    deadline = time.monotonic() + timeout_s
    while not (value := condition()):
        assert time.monotonic() < deadline, f"{what}: not within {timeout_s:.0f} s"
        time.sleep(POLL_S)
    return value
