"""The confidence means what it says: high where the reported lane is right, low where it is not
(rendered scenes at the preset's work resolution, and bird's-eye masks drawn from known lines;
scripts/fit_confidence.py gives the full table)."""

from __future__ import annotations

import numpy as np
import pytest

from lanetrack.config import CONFIG_DIR, PerspectiveConfig, SearchConfig, TrackingConfig, load_config
from lanetrack.engine.pipeline import Pipeline
from lanetrack.frame import Frame
from lanetrack.geometry.birdseye import build_birdseye
from lanetrack.geometry.camera import CameraModel
from lanetrack.io.video import VideoInfo
from lanetrack.synth.renderer import renderer_for
from lanetrack.synth.rig import PRESET_CAMERA
from lanetrack.synth.scenarios import scenario
from lanetrack.tools.evaluate import evaluate
from lanetrack.tracking.lane_tracker import LaneTracker
from tests.support.masks import render, run, truth_fits

CONFIG = load_config(CONFIG_DIR / "udacity.toml")
SIZE = (640, 360)
FRAMES = 40


def confidences_and_rightness(name: str, camera: str = PRESET_CAMERA,
                              **overrides) -> tuple[np.ndarray, np.ndarray]:
    scene = scenario(name, size=SIZE, duration_s=FRAMES / 25.0, **overrides)
    renderer, pipeline = renderer_for(scene, CONFIG, camera), Pipeline(CONFIG, VideoInfo(*SIZE, scene.fps, FRAMES))
    confidence, right = [], []
    for index in range(FRAMES):
        rendered = renderer.frame(index)
        record = pipeline.process(Frame(index, index / scene.fps, rendered.image, 0.0)).record.to_dict()
        confidence.append(record["confidence"])
        right.append(evaluate([rendered.truth], [record]).confidence[0].share_right == 1.0)
    return np.array(confidence), np.array(right)


@pytest.mark.slow
def test_confident_lanes_are_right_and_wrong_lanes_are_not_confident():
    confidence, right = confidences_and_rightness("gentle_curves")
    assert right.all() and np.median(confidence) >= 0.9
    # deep shadows over faded, worn paint: the lane is lost, held and wrong on part of the frames
    confidence, right = confidences_and_rightness("shadows_concrete", shadows=0.7, paint_contrast=0.3, paint_wear=0.5)
    assert (~right).sum() >= 5
    assert right[confidence >= 0.8].all()
    assert (confidence[~right] < 0.3).all()


@pytest.mark.slow
def test_a_preset_that_does_not_fit_the_camera_is_not_confident():
    # the wide camera filmed, the Udacity preset used: the right boundary is reported ~0.7 m off
    # on every frame, yet both lines are found and pass the lane checks
    confidence, right = confidences_and_rightness("gentle_curves", camera="wide")
    assert not right.any()
    assert np.median(confidence) < 0.3 and np.percentile(confidence, 90) < 0.5


def test_a_line_taken_up_again_off_the_lane_width_is_not_confident():
    """The dashed right line fades out for 12 frames (held a lane width off the left one), then
    a line 0.5 m farther right takes its place (a seam, the base of a wall): it passes the lane
    checks and is taken up, but the lane's width jumped, so that lane is not trusted."""
    birdseye = build_birdseye(CameraModel.ideal((1280, 720)), PerspectiveConfig(ym_per_px=0.0476))
    tracker = LaneTracker(birdseye, SearchConfig(), TrackingConfig(), 25.0)
    rng = np.random.default_rng(3)
    off_px = 0.5 / birdseye.xm_per_px
    confidence, taken_up = [], None
    for frame in range(60):
        left, right = truth_fits(frame)
        lines = [left] if 30 <= frame < 42 else [left, right + [0, 0, off_px] if frame >= 42 else right]
        lane = run(tracker, render(lines, frame, rng))
        confidence.append(lane.confidence)
        if "right line recovered" in lane.events:
            taken_up = frame
    assert min(confidence[10:42]) >= 0.8  # the lane as it was, and with the right line held
    assert taken_up is not None and taken_up >= 42
    # from the frame after (the filter moves onto the new line over two frames)
    assert max(confidence[taken_up + 1:taken_up + 11]) < 0.3
