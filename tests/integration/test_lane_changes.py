"""Lane changes the tracker was not tuned on: seeded `lane_change_varied` scenes (one or two
changes of 2-8 s, either direction, lanes 3.0-3.9 m wide), rendered at the preset's work
resolution and tracked from a cold start: every change reported once, near its crossing, and no
spurious change (a change and change-back at one crossing)."""

from __future__ import annotations

import pytest

from lanetrack.config import CONFIG_DIR, load_config
from lanetrack.synth.scenarios import LANE_CHANGE_VARIANTS, scenario
from lanetrack.tools.evaluate import CHANGE_WINDOW_FRAMES, evaluate
from lanetrack.tools.rendered import render_and_track

pytestmark = pytest.mark.slow  # renders and tracks 20 clips of 6-19 s

CONFIG = load_config(CONFIG_DIR / "udacity.toml")
SIZE = (640, 360)
SEEDS = range(20)
MIN_ACCURACY = 0.95


@pytest.mark.parametrize("seed", SEEDS)
def test_every_lane_change_is_reported_once_and_none_is_spurious(seed):
    scene = scenario(LANE_CHANGE_VARIANTS, seed=seed, size=SIZE)
    truth, telemetry = render_and_track(scene, CONFIG)
    report = evaluate(truth, telemetry)
    changes = report.lane_changes
    events = [(r["frame"], e) for r in telemetry for e in r["events"] if e.startswith("lane change")]
    assert changes is not None and changes.truth == len(scene.lateral_moves)
    assert changes.reported == changes.truth and changes.spurious == 0, (scene.lateral_moves, events)
    assert all(abs(delay) <= CHANGE_WINDOW_FRAMES for delay in changes.delays_frames)
    assert report.tusimple_accuracy is not None and report.tusimple_accuracy >= MIN_ACCURACY
    assert telemetry[-1]["lane_index"] == truth[-1]["lane_index"]
