"""The confidence means what it says: high where the reported lane is right, low where it is not
(rendered scenes at the preset's work resolution; tests/fit_confidence.py gives the full table)."""

from __future__ import annotations

import numpy as np
import pytest

from lanetrack.config import CONFIG_DIR, load_config
from lanetrack.evaluate import evaluate
from lanetrack.pipeline import Pipeline
from lanetrack.sources import Frame
from lanetrack.synth import renderer_for, scenario
from lanetrack.video import VideoInfo

CONFIG = load_config(CONFIG_DIR / "udacity.toml")
SIZE = (640, 360)
FRAMES = 40


def confidences_and_rightness(name: str, **overrides) -> tuple[np.ndarray, np.ndarray]:
    scene = scenario(name, size=SIZE, duration_s=FRAMES / 25.0, **overrides)
    renderer, pipeline = renderer_for(scene, CONFIG), Pipeline(CONFIG, VideoInfo(*SIZE, scene.fps, FRAMES))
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
    # deep shadows over faded paint: the lane is lost, held and wrong on part of the frames
    confidence, right = confidences_and_rightness("shadows_concrete", shadows=0.7, paint_contrast=0.3)
    assert (~right).sum() >= 5
    assert right[confidence >= 0.8].all()
    assert (confidence[~right] < 0.3).all()
