"""Acceptance: the tracker meets the targets on every named scenario and on the sample.

- Each named scenario (fixed seed, the road exactly as defined) is rendered fresh for its first
  REDUCED_S seconds at SIZE, tracked from a cold start and scored; `easy_straight` goes through
  the real path (render -> H.264 MP4 -> decode), the others feed the rendered frames to the
  pipeline in-process. Targets without data in that window (radius on a straight) are skipped.
- The embedded sample (the curved `mixed` scenario, 10 s at 1280x720, H.264) is tracked whole
  against its shipped ground truth, which does exercise the radius and curvature targets.

LANETRACK_SCENARIOS_FULL=1 runs every scenario at its default size and full duration instead
(minutes per scenario); the closing notes report that table.
"""

from __future__ import annotations

import os

import numpy as np
import pytest

from lanetrack.config import CONFIG_DIR, SAMPLE_TRUTH, SAMPLE_VIDEO, load_config
from lanetrack.engine.session import track
from lanetrack.outputs.telemetry import read_records
from lanetrack.synth.renderer import render_clip
from lanetrack.synth.scenarios import SCENARIOS, Scene, scenario
from lanetrack.tools.rendered import render_and_track as tools_render_and_track
from lanetrack.tools.evaluate import RADIUS_EVAL_MAX_M, TARGETS, EvalReport, evaluate, format_report

pytestmark = pytest.mark.slow  # renders and tracks every scenario

CONFIG = load_config(CONFIG_DIR / "udacity.toml")
FULL = os.environ.get("LANETRACK_SCENARIOS_FULL", "") not in ("", "0")
SIZE = (640, 360)  # the preset's work resolution; intrinsics and the src quad scale with it
REDUCED_S = 2.0
MP4_SCENARIO = "easy_straight"
MIN_RADIUS_FRAMES = 100  # the sample must really test the radius target


def check_targets(label: str, report: EvalReport) -> None:
    failures = report.failures()
    assert not failures, (f"{label}: tracker misses the targets {TARGETS}:\n  "
                          + "\n  ".join(failures) + "\n" + format_report(report))


@pytest.mark.parametrize("name", list(SCENARIOS))
def test_tracker_meets_targets_on_scenario(name, tmp_path):
    scene = scenario(name) if FULL else scenario(name, size=SIZE, duration_s=REDUCED_S)
    if name == MP4_SCENARIO or FULL:
        summary = render_clip(scene, CONFIG, tmp_path / f"{name}.mp4", tmp_path / f"{name}.truth.jsonl")
        truth = read_records(summary.truth)
        telemetry = [result.record.to_dict() for result in track(summary.video, CONFIG)]
    else:
        truth, telemetry = render_and_track(scene)
    assert len(telemetry) == len(truth) == scene.frame_count
    check_targets(f"{name} ({scene.frame_count} frames at {scene.size[0]}x{scene.size[1]})", evaluate(truth, telemetry))


def render_and_track(scene: Scene) -> tuple[list[dict], list[dict]]:
    """The scene's truth and the pipeline's telemetry, frame by frame in-process."""
    return tools_render_and_track(scene, CONFIG)


def assert_on_the_paint(scene: Scene, truth: list[dict], telemetry: list[dict]) -> None:
    """Every frame's lane found, as wide as it is and steady, both boundaries on the paint."""
    report = evaluate(truth, telemetry)
    assert report.detection_rate == 1.0
    widths = [record["lane_width_m"] for record in telemetry]
    assert np.std(widths) <= 0.03 and abs(np.mean(widths) - scene.lane_width_m) <= 0.05, widths
    for lane in ("left", "right"):
        near = report.x_error_px[lane]["near"]
        assert near.median is not None and near.p95 is not None
        assert abs(near.median) <= 2 and near.p95 <= 8, (lane, near)
    assert report.offset_error_m.median is not None and abs(report.offset_error_m.median) <= 0.05


def test_a_straight_road_with_a_pale_strip_and_overpass_shadows_reads_straight():
    """`seam_overpass`: a pale strip of surfacing beside a tar seam runs in the lane, solid where
    the right line is dashed, wandering to within 0.15 m of it, under overpass shadows. It must
    lose against the line: the lane as wide as it is, the road straight, the boundaries on the
    paint (the issue's targets for new scenarios)."""
    scene = scenario("seam_overpass", size=SIZE, duration_s=REDUCED_S)
    truth, telemetry = render_and_track(scene)
    assert_on_the_paint(scene, truth, telemetry)
    # straight: no frame curves tighter than a 3 km radius (the strip read as the line bends
    # the fit toward it, 500-900 m)
    assert max(abs(record["curvature_1pm"]) for record in telemetry) < 1 / 3000


@pytest.mark.parametrize("name", ["dark_crack", "seam_crack"])
def test_cracks_and_seams_in_the_lane_are_not_paint(name):
    """A dark crack or tar line reaching the dashed line, a seam between two shades of pavement
    (darker or lighter beyond it) beside either line: none is lighter than the road on both
    sides, so none becomes a boundary (a crack taken for the dashed line narrows the lane)."""
    scene = scenario(name, size=SIZE, duration_s=REDUCED_S)
    assert_on_the_paint(scene, *render_and_track(scene))


def test_a_camera_pitched_unlike_its_preset_finds_the_lane_at_once():
    """`pitched_camera`: the preset's camera looks 1 deg higher than the preset has it, so the
    straight lines converge in the bird's-eye view (over 1 m across its height). Both lines
    share their bend but not their heading, and the lane is measured from the first frames,
    as wide as it is, on the paint."""
    scene = scenario("pitched_camera", size=SIZE, duration_s=REDUCED_S)
    truth, telemetry = render_and_track(scene)
    assert_on_the_paint(scene, truth, telemetry)
    assert all(record["source"] not in ("none", "predicted") for record in telemetry[2:])


def test_tracker_meets_targets_on_embedded_sample():
    truth = read_records(SAMPLE_TRUTH)
    telemetry = [result.record.to_dict() for result in track(SAMPLE_VIDEO, CONFIG)]
    assert len(telemetry) == len(truth) == 250
    report = evaluate(truth, telemetry)
    check_targets("embedded sample", report)
    assert report.radius_rel_error.count >= MIN_RADIUS_FRAMES, (
        f"only {report.radius_rel_error.count} frames with |R| < {RADIUS_EVAL_MAX_M:g} m")
