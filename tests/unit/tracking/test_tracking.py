"""The Kalman line tracker on generated bird's-eye sequences with known lane polynomials."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from lanetrack.config import PerspectiveConfig, SearchConfig, TrackingConfig
from lanetrack.geometry.birdseye import build_birdseye
from lanetrack.geometry.camera import CameraModel
from lanetrack.geometry.measure import polyval
from lanetrack.tracking.lane_tracker import LaneTracker
from lanetrack.tracking.line import pivot_transform
from tests.support.masks import SCALE, WORK_SHAPE, render, run, truth_fits

ROWS = np.arange(0, 721, 20.0)


@pytest.fixture(scope="module")
def birdseye():
    return build_birdseye(CameraModel.ideal((1280, 720)), PerspectiveConfig(ym_per_px=0.0476))


def max_error(coeffs: np.ndarray, truth: np.ndarray) -> float:
    return float(np.max(np.abs(polyval(coeffs, ROWS) - polyval(truth, ROWS))))


def test_filter_halves_the_error_of_raw_fits(birdseye):
    rng = np.random.default_rng(7)
    tracked = LaneTracker(birdseye, SearchConfig(), TrackingConfig(), 25.0)
    raw = LaneTracker(birdseye, SearchConfig(), TrackingConfig(enabled=False), 25.0)
    errors = {"tracked": [], "raw": []}
    for frame in range(120):
        truth = truth_fits(frame)
        mask = render(truth, frame, rng, jitter_px=6.0)
        for name, tracker in (("tracked", tracked), ("raw", raw)):
            lane = run(tracker, mask)
            assert lane.detected
            if frame >= 20:  # after the filter has settled
                errors[name].append(max(max_error(lane.left, truth[0]), max_error(lane.right, truth[1])))
    assert np.mean(errors["tracked"]) * 2 <= np.mean(errors["raw"])


def test_blank_noise_and_false_line_frames_are_bridged(birdseye):
    rng = np.random.default_rng(11)
    tracker = LaneTracker(birdseye, SearchConfig(), TrackingConfig(), 25.0)
    previous_confidence = 1.0  # the last frame's (first compared at frame 20)
    for frame in range(80):
        truth = truth_fits(frame)
        if 20 <= frame <= 24:
            mask = np.zeros(WORK_SHAPE, np.uint8)
        elif frame == 40:
            mask = np.where(rng.random(WORK_SHAPE) < 0.08, 255, 0).astype(np.uint8)
        elif frame == 60:  # paint washed out, a tar seam crossing the lane instead
            mask = np.zeros(WORK_SHAPE, np.uint8)
            cv2.line(mask, (int(polyval(truth[0], 720) * SCALE), 359), (int(polyval(truth[1], 0) * SCALE), 0), 255, 7)
        else:
            mask = render(truth, frame, rng, jitter_px=2.0)
        lane = run(tracker, mask)
        assert lane.detected, frame
        assert max_error(lane.left, truth[0]) < 20 and max_error(lane.right, truth[1]) < 20, frame
        if frame in (20, 21, 22, 23, 24, 40, 60):
            assert lane.source == "predicted", frame
            assert lane.confidence < previous_confidence, frame  # no measurement: less sure
        elif frame > 26:
            assert lane.source == "look_ahead", frame
        assert lane.measurement is not None and np.isfinite(lane.measurement.radius_m)
        previous_confidence = lane.confidence


def test_lost_lane_restarts_search_and_recovers(birdseye):
    rng = np.random.default_rng(5)
    config = TrackingConfig(max_lost_frames=3, hold_frames=3)
    tracker = LaneTracker(birdseye, SearchConfig(), config, 25.0)
    events, sources = [], []
    for frame in range(30):
        blank = 8 <= frame < 16
        mask = np.zeros(WORK_SHAPE, np.uint8) if blank else render(truth_fits(frame), frame, rng)
        lane = run(tracker, mask)
        events += lane.events
        sources.append(lane.source)
    assert "lane lost: search restarted" in events
    assert sources[15] == "none"
    assert sources[16] == "sliding_window" and sources[-1] == "look_ahead"


def test_one_line_lost_is_held_at_the_lane_width(birdseye):
    rng = np.random.default_rng(2)
    tracker = LaneTracker(birdseye, SearchConfig(), TrackingConfig(), 25.0)
    for frame in range(40):
        left, right = truth_fits(frame)
        fits = [left, right] if frame < 20 else [left]
        lane = run(tracker, render(fits, frame, rng))
    assert lane.detected and lane.accepted == (True, False)
    assert max_error(lane.right, right) < 20
    assert lane.measurement.lane_width_m == pytest.approx(3.7, abs=0.2)
    assert [len(h) for h in lane.history] == [TrackingConfig().history] * 2  # kept for the mini-map
    held = tracker.lines["right"]
    assert held.frames_since_update == 20 and held.base_m == pytest.approx(lane.measurement.right_base_m)
    assert tracker.lines["left"].curvature_1pm == pytest.approx(lane.measurement.curvature_1pm, abs=2e-4)


def test_reset_forgets_the_lane(birdseye):
    tracker = LaneTracker(birdseye, SearchConfig(), TrackingConfig(), 25.0)
    run(tracker, render(truth_fits(0), 0, np.random.default_rng(0)))
    tracker.reset()
    assert all(not line.initialized for line in tracker.lines.values())
    assert tracker.search(np.zeros(WORK_SHAPE, np.uint8)).method == "sliding_window"


def test_pivot_transform_rewrites_the_same_curve():
    coeffs = np.array([2e-8, 1e-4, -0.1, 400.0])
    pivot = 818.0
    d, a, b, c = pivot_transform(pivot) @ coeffs
    y = np.linspace(0, 900, 7)
    u = y - pivot
    assert np.allclose(d * u**3 + a * u**2 + b * u + c, polyval(coeffs, y))
