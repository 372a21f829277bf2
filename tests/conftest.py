"""Shared fixtures: the Udacity preset and camera, the real Udacity/P1 data (skipped with a reason
when absent) and generated road frames. Helpers that are not fixtures are in tests/support/."""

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
from tests.support.paths import UDACITY, UDACITY_CLIP, require

GENERATED_FRAMES = (0, 12, 24)  # of the embedded sample's scene: a curve, shadows, concrete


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
