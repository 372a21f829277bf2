"""Lane changes and departure warnings, on rendered scenes whose ground truth knows when the
vehicle crosses a line (short windows around one crossing, at the preset's work resolution)."""

from __future__ import annotations

import pytest

from lanetrack.config import CONFIG_DIR, LanetrackConfig, load_config
from lanetrack.engine.pipeline import Pipeline
from lanetrack.frame import Frame
from lanetrack.io.video import VideoInfo
from lanetrack.synth.renderer import renderer_for
from lanetrack.synth.scenarios import scenario
from lanetrack.tools.evaluate import CHANGE_WINDOW_FRAMES, evaluate

CONFIG = load_config(CONFIG_DIR / "udacity.toml")
SIZE = (640, 360)
SETTLE_TARGET_FRAMES = 10
MIN_WARNING_LEAD_S = 0.5


def track(name: str, frames: int, config: LanetrackConfig = CONFIG) -> tuple[list[dict], list[dict]]:
    """Truth and telemetry of the first `frames` frames of a scenario, rendered and tracked in-process."""
    scene = scenario(name, size=SIZE)
    renderer = renderer_for(scene, config)
    pipeline = Pipeline(config, VideoInfo(*SIZE, scene.fps, frames))
    truth, telemetry = [], []
    for index in range(frames):
        rendered = renderer.frame(index)
        truth.append(rendered.truth)
        telemetry.append(pipeline.process(Frame(index, index / scene.fps, rendered.image, 0.0)).record.to_dict())
    return truth, telemetry


@pytest.fixture(scope="module")
def first_lane_change():
    return track("lane_change", 110)  # the vehicle's center crosses the dashed line at 3 s (frame 75)


@pytest.mark.slow
def test_lane_change_truth_moves_the_ego_lane(first_lane_change):
    truth, _ = first_lane_change
    indices = [record["lane_index"] for record in truth]
    crossing = indices.index(1)
    assert set(indices[:crossing]) == {0} and set(indices[crossing:]) == {1}
    before, after = truth[crossing - 1], truth[crossing]
    # the offset jumps from the right edge of the old lane to the left edge of the new one
    assert before["offset_m"] == pytest.approx(1.85, abs=0.1) and after["offset_m"] == pytest.approx(-1.85, abs=0.1)


@pytest.mark.slow
def test_lane_change_is_reported_once_at_the_crossing_and_tracking_goes_on(first_lane_change):
    truth, telemetry = first_lane_change
    changes = evaluate(truth, telemetry).lane_changes
    assert changes.truth == 1 and changes.reported == 1 and changes.spurious == 0
    assert abs(changes.delays_frames[0]) <= CHANGE_WINDOW_FRAMES
    assert changes.settle_frames[0] is not None and changes.settle_frames[0] <= SETTLE_TARGET_FRAMES
    crossing = next(i for i, record in enumerate(truth) if record["lane_index"] == 1)
    assert all(record["detected"] for record in telemetry[crossing - 10:])
    assert [record["lane_index"] for record in telemetry[-10:]] == [1] * 10


@pytest.mark.slow
def test_departure_warning_starts_before_the_wheel_crosses():
    truth, telemetry = track("drift", 95)  # drifting right, a wheel over the line at about 2.75 s
    departures = evaluate(truth, telemetry).departures
    assert departures.onsets == 1 and departures.false_warnings == 0
    assert departures.leads_s[0] is not None and departures.leads_s[0] >= MIN_WARNING_LEAD_S
    events = [event for record in telemetry for event in record["events"] if event.startswith("departure")]
    assert events and events[0].startswith("departure warning right")


@pytest.mark.slow
def test_an_uncertain_lane_warns_of_no_departure_and_says_why():
    """The same drift with every lane counted uncertain (`min_confidence` 1): the wheel's crossing
    is not warned of, and the telemetry says the warning was held back and why."""
    strict = load_config(CONFIG_DIR / "udacity.toml", ["tracking.min_confidence=1.0"])
    _, telemetry = track("drift", 95, strict)
    events = [event for record in telemetry for event in record["events"] if event.startswith("departure")]
    assert all(record["departure"] is None for record in telemetry)
    assert events and all(" held back: confidence " in event for event in events), events
