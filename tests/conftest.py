"""Shared fixtures: the real Udacity/P1 data (skipped with a reason when absent) and generated data."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from lanetrack.config import CONFIG_DIR, load_config
from lanetrack.geometry.birdseye import build_birdseye
from lanetrack.geometry.camera import CameraModel
from lanetrack.synth.renderer import renderer_for
from lanetrack.synth.scenarios import SAMPLE_SCENARIO, scenario

PROJECT_ROOT = Path(__file__).resolve().parent.parent
DATA_DIR = PROJECT_ROOT.parent / "shared" / "data"
UDACITY = DATA_DIR / "udacity"
P1 = DATA_DIR / "p1"
UDACITY_CLIP = UDACITY / "clips" / "project_video_first7s.mp4"
GENERATED_FRAMES = (0, 12, 24)  # of the embedded sample's scene: a curve, shadows, concrete


def require(path: Path) -> Path:
    if not path.exists():
        pytest.skip(f"real data not available: {path} (the shared data folder is absent)")
    return path


@pytest.fixture(scope="session")
def udacity_config():
    return load_config(CONFIG_DIR / "udacity.toml")


@pytest.fixture(scope="session")
def udacity_camera() -> CameraModel:
    return CameraModel.load(CONFIG_DIR / "udacity_camera.json")


@pytest.fixture(scope="session")
def udacity_birdseye(udacity_camera, udacity_config):
    return build_birdseye(udacity_camera, udacity_config.perspective)


@pytest.fixture(scope="session")
def udacity_images() -> list[Path]:
    return sorted(require(UDACITY / "test_images").glob("*.jpg"))


@pytest.fixture(scope="session")
def udacity_clip() -> Path:
    return require(UDACITY_CLIP)


@pytest.fixture(scope="session")
def generated_images(udacity_config) -> list[np.ndarray]:
    """1280x720 road frames rendered by lanetrack.synth.renderer through the calibrated Udacity camera (its
    lens included), so the checks made on the real test images run without ../shared/data too."""
    renderer = renderer_for(scenario(SAMPLE_SCENARIO, duration_s=1.0), udacity_config)
    return [renderer.frame(index).image for index in GENERATED_FRAMES]


@pytest.fixture(params=["generated", "real"])
def road_images(request) -> list[np.ndarray]:
    """Input frames of a road: generated (always) and the real Udacity test images (when present)."""
    if request.param == "generated":
        return request.getfixturevalue("generated_images")
    return [cv2.imread(str(path)) for path in request.getfixturevalue("udacity_images")]


def draw_lane_mask(shape: tuple[int, int], scale: float, fits: list[np.ndarray], width_px: float = 14,
                   dashed: tuple[int, ...] = (), rng: np.random.Generator | None = None,
                   noise: float = 0.0) -> np.ndarray:
    """A work-resolution bird's-eye mask with lines x = f(y) (canvas px), optionally dashed
    (indices into `fits`) and with a fraction `noise` of random pixels switched on."""
    height, width = shape
    mask = np.zeros(shape, np.uint8)
    y_canvas = (np.arange(height) + 0.5) / scale - 0.5
    x_canvas = (np.arange(width) + 0.5) / scale - 0.5
    for index, coeffs in enumerate(fits):
        center = np.polyval(coeffs, y_canvas)
        on = np.abs(x_canvas[None, :] - center[:, None]) <= width_px / 2
        if index in dashed:
            on &= ((y_canvas // 60) % 3 == 0)[:, None]
        mask[on] = 255
    if noise and rng is not None:
        mask[rng.random(shape) < noise] = 255
    return mask
