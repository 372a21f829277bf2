"""A real headless browser for the report tests: Debian's chromium, run as the CI runs it (as
root, so without its sandbox), with a fresh profile and no network of its own."""

from __future__ import annotations

import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pytest

FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
         "--disable-component-update", "--disable-sync", "--no-first-run", "--enable-logging=stderr", "--v=0")
TIMEOUT_S = 120  # a loaded machine starts chromium in seconds; a hang ends the test, not the suite


def chromium() -> str:
    found = shutil.which("chromium")
    if found is None:
        pytest.skip("chromium is not installed (.ci/run installs it with apt-get)")
    return found


@dataclass(frozen=True)
class Loaded:
    console: list[str]  # the page's console messages (chromium logs them as CONSOLE lines)
    screenshot: np.ndarray | None  # BGR, when one was asked for
    dom: str  # the DOM after the page's scripts ran, without a screenshot


def load(page: Path, *, screenshot: bool = True, dump_dom: bool = False, size: tuple[int, int] = (1200, 1600)) -> Loaded:
    with tempfile.TemporaryDirectory() as profile:
        png = Path(profile) / "shot.png"
        # headless chromium exits once it has taken the screenshot or printed the DOM
        mode = [f"--screenshot={png}"] if screenshot and not dump_dom else ["--dump-dom"]
        result = subprocess.run([chromium(), *FLAGS, f"--user-data-dir={profile}/user", f"--window-size={size[0]},{size[1]}",
                                 *mode, page.resolve().as_uri()],
                                capture_output=True, text=True, timeout=TIMEOUT_S, check=False)
        assert result.returncode == 0, result.stderr[-2000:]
        console = [line for line in result.stderr.splitlines() if ":CONSOLE" in line or "Uncaught" in line]
        image = cv2.imread(str(png)) if screenshot and not dump_dom else None
    return Loaded(console, image, result.stdout)
