"""Where the tests' inputs are: the checkout, the real Udacity/P1 data beside it (skipped with a
reason when absent), the pinned reference telemetry and the fake camera driver's source."""

from __future__ import annotations

from pathlib import Path

import pytest

SUPPORT_DIR = Path(__file__).resolve().parent
TESTS_DIR = SUPPORT_DIR.parent
PROJECT_ROOT = TESTS_DIR.parent
TEST_DATA_DIR = TESTS_DIR / "data"
DATA_DIR = PROJECT_ROOT.parent / "shared" / "data"
UDACITY = DATA_DIR / "udacity"
P1 = DATA_DIR / "p1"
UDACITY_CLIP = UDACITY / "clips" / "project_video_first7s.mp4"
FAKE_V4L2_SOURCE = SUPPORT_DIR / "fake_v4l2.c"


def require(path: Path) -> Path:
    """`path`, or the test skipped with a reason when the shared data folder is absent."""
    if not path.exists():
        pytest.skip(f"real data not available: {path} (the shared data folder is absent)")
    return path
