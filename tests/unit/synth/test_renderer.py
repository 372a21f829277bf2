"""Renderer: the mount derived from the preset, and ground truth that matches the pixels."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lanetrack.config import load_config
from lanetrack.geometry.birdseye import build_birdseye, quad_rows
from lanetrack.geometry.camera import CameraModel, camera_for
from lanetrack.io.video import read_frames
from lanetrack.outputs.telemetry import read_records
from lanetrack.synth.renderer import Renderer, render_clip, renderer_for
from lanetrack.synth.rig import CAMERAS
from lanetrack.synth.scenarios import SCENARIOS, Scene, scenario

CONFIG = load_config()
SMALL = (640, 360)
# Flat, clean scenes: the line profile over the background is the line's coverage only.
CLEAN = {"asphalt_texture": 0.0, "shadows": 0.0, "concrete": 0.0, "vehicles": 0, "paint_wear": 0.0,
             "noise_sigma": 0.0, "brightness_variation": 0.0}
CENTER_TOLERANCE_PX = 1.5
WINDOW_PX = {360: 20, 720: 40}
PAINT_THRESHOLD = 6.0  # summed |BGR difference| below this is background


def line_center(image: np.ndarray, row: int, x: float) -> float | None:
    """Centroid of the paint around x on one row, or None where there is no full paint there."""
    half = WINDOW_PX[image.shape[0]]
    lo, hi = max(0, int(x) - half), min(image.shape[1], int(x) + half + 1)
    window = image[row - 3: row + 4, lo:hi].astype(np.float64)
    background = np.median(window, axis=1, keepdims=True)
    weight = np.clip(np.abs(window - background).sum(axis=2) - PAINT_THRESHOLD, 0, None)
    mass = weight.sum(axis=1)
    if mass[3] < 50 or mass[3] < 0.9 * mass.max():  # a dash end or a gap: not a full line
        return None
    return lo + float((weight[3] * np.arange(hi - lo)).sum() / mass[3])


def check_truth_matches_pixels(renderer: Renderer, frames: list[int], last_row: int | None = None) -> int:
    """Truth x against the paint's centroid, on rows down to `last_row` (the measuring window
    must not reach into a hood)."""
    checked = 0
    for index in frames:
        rendered = renderer.frame(index)
        truth = rendered.truth
        for key in ("left_x", "right_x"):
            for row, x in list(zip(truth["rows"], truth[key]))[3:-3:4]:
                if x is None or (last_row is not None and row > last_row):
                    continue
                measured = line_center(rendered.image, row, x)
                if measured is None:
                    continue
                assert abs(measured - x) <= CENTER_TOLERANCE_PX, (index, key, row, measured, x)
                checked += 1
    return checked


@pytest.mark.parametrize("name", ["easy_straight", "tight_curves", "gentle_curves"])
def test_truth_matches_rendered_lines(name):
    renderer = renderer_for(scenario(name, size=SMALL, duration_s=6.0, **CLEAN), CONFIG)
    assert check_truth_matches_pixels(renderer, [0, 60, 120]) > 80


def test_truth_matches_rendered_lines_at_720p():
    renderer = renderer_for(scenario("tight_curves", duration_s=4.0, **CLEAN), CONFIG)
    assert check_truth_matches_pixels(renderer, [50]) > 30


def test_mount_is_derived_from_the_preset_and_maps_the_lane_to_the_dst_rectangle():
    renderer = renderer_for(scenario("easy_straight", size=SMALL, drift_m=0.0, **CLEAN), CONFIG)
    mount = renderer.mount
    assert mount.height_m == pytest.approx(1.19, abs=0.01)
    assert mount.pitch_deg == pytest.approx(-1.77, abs=0.01)
    assert mount.yaw_deg == pytest.approx(1.72, abs=0.01)
    birdseye = build_birdseye(camera_for(CONFIG, SMALL), CONFIG.perspective)
    truth = renderer.frame(0).truth
    for key, expected in (("left_x", 320), ("right_x", 960)):
        points = np.array([(x, row) for row, x in zip(truth["rows"], truth[key]) if x is not None])
        canvas_x = birdseye.input_to_canvas(points)[:, 0]
        # Straight lane: vertical in the canvas at the dst lines (the 19 px is the preset's own asymmetry).
        assert np.ptp(canvas_x) < 1.0
        assert abs(np.mean(canvas_x) - expected) < 25


def test_zero_yaw_option_makes_a_straight_lane_slant_in_the_canvas():
    renderer = renderer_for(scenario("easy_straight", size=SMALL, drift_m=0.0, camera_yaw_deg=0.0, **CLEAN), CONFIG)
    birdseye = build_birdseye(camera_for(CONFIG, SMALL), CONFIG.perspective)
    truth = renderer.frame(0).truth
    points = np.array([(x, row) for row, x in zip(truth["rows"], truth["left_x"]) if x is not None])
    assert np.ptp(birdseye.input_to_canvas(points)[:, 0]) > 100


def _lane_center(truth: dict, position: int) -> float:
    return (truth["left_x"][position] + truth["right_x"][position]) / 2


def test_signs_of_curvature_and_offset_follow_the_telemetry_conventions():
    straight = renderer_for(scenario("easy_straight", size=SMALL, duration_s=8.0, **CLEAN), CONFIG)
    truths = [straight.frame(i).truth for i in range(0, 200, 10)]
    offsets = [t["offset_m"] for t in truths]
    centers = [_lane_center(t, -1) for t in truths]
    assert np.ptp(offsets) > 0.2
    # Vehicle right of the lane center (offset > 0): the lane appears further left.
    assert np.corrcoef(offsets, centers)[0, 1] < -0.99
    reference = _lane_center(truths[0], 0) - _lane_center(truths[0], -1)
    curved = renderer_for(scenario("tight_curves", size=SMALL, duration_s=8.0, **CLEAN), CONFIG)
    bends = 0
    for i in range(0, 200, 10):
        truth = curved.frame(i).truth
        if abs(truth["curvature_1pm"]) > 1 / 800 and None not in (truth["left_x"][0], truth["right_x"][0]):
            bend = _lane_center(truth, 0) - _lane_center(truth, -1) - reference
            assert math.copysign(1, bend) == math.copysign(1, truth["curvature_1pm"])  # + bends right
            bends += 1
    assert bends >= 3


def test_scenarios_are_deterministic_and_seeds_matter():
    scene = scenario("shadows_concrete", size=(320, 180), duration_s=1.0)
    a, b = renderer_for(scene, CONFIG).frame(7), renderer_for(scene, CONFIG).frame(7)
    assert np.array_equal(a.image, b.image) and a.truth == b.truth
    other = renderer_for(scene.model_copy(update={"seed": 99}), CONFIG).frame(7)
    assert not np.array_equal(a.image, other.image)
    assert set(SCENARIOS) >= {"easy_straight", "gentle_curves", "shadows_concrete", "worn_paint", "tight_curves"}


def test_truth_record_format():
    renderer = renderer_for(scenario("tight_curves", size=SMALL, duration_s=6.0), CONFIG)
    truth = renderer.frame(125).truth  # 85 m in: past the lead straight (at most 70 m)
    assert truth["rows"] == list(range(230, 360))  # every row from the quad top (460 at 720p)
    assert list(quad_rows(CONFIG.perspective, 720)[[0, -1]]) == [460, 719]
    assert len(truth["left_x"]) == len(truth["right_x"]) == len(truth["rows"])
    assert truth["frame"] == 125 and truth["time_s"] == pytest.approx(125 / 25)
    assert 1 / 700 < abs(truth["curvature_1pm"]) < 1 / 240
    assert truth["source"] == "truth" and truth["detected"] is True
    assert truth["radius_m"] == pytest.approx(1 / abs(truth["curvature_1pm"]), rel=1e-3)
    assert all(x is None or 0 <= x <= 639 for x in truth["left_x"] + truth["right_x"])


def test_scene_rejects_unknown_and_out_of_range_parameters():
    with pytest.raises(ValueError):
        Scene(lane_width=3.5)
    with pytest.raises(ValueError):
        Scene(drift_m=0.8)
    with pytest.raises(KeyError, match="easy_straight"):
        scenario("nope")


def test_render_clip_writes_h264_and_one_truth_record_per_frame(tmp_path):
    scene = scenario("mixed", size=(320, 180), duration_s=0.4)
    summary = render_clip(scene, CONFIG, tmp_path / "clip.mp4", tmp_path / "clip.truth.jsonl")
    info, frames = read_frames(summary.video)
    assert (info.width, info.height) == (320, 180) and sum(1 for _ in frames) == 10
    records = read_records(summary.truth)
    assert [r["frame"] for r in records] == list(range(10))


def _wide(name: str = "easy_straight", camera: str = "wide", **overrides):
    return renderer_for(scenario(name, size=SMALL, **{**CLEAN, **overrides}), CONFIG, camera)


def test_wide_camera_truth_matches_rendered_lines():
    renderer = _wide("tight_curves", duration_s=6.0)
    hood_top = SMALL[1] * (1 - CAMERAS["wide"].hood_fraction)
    assert check_truth_matches_pixels(renderer, [0, 60, 120], last_row=int(hood_top) - 5) > 60


def test_the_rolled_camera_tilts_the_horizon_and_its_truth_follows():
    tilts = {}
    for camera in ("wide", "wide_rolled"):
        image = _wide(camera=camera, duration_s=0.2).frame(0).image.astype(int)
        sky = image[..., 0] > image[..., 1] + 20  # blue over the green of the fields
        left, right = (int(np.argmin(sky[:, column])) for column in (20, SMALL[0] - 20))
        tilts[camera] = math.degrees(math.atan((right - left) / (SMALL[0] - 40)))
    assert abs(tilts["wide"]) < 0.5
    assert tilts["wide_rolled"] == pytest.approx(CAMERAS["wide_rolled"].roll_deg, abs=0.75)  # falls to the right
    renderer = _wide("tight_curves", camera="wide_rolled", duration_s=6.0)
    # the hood tilts with the camera: its right end is lower
    hood_top = SMALL[1] * (1 - CAMERAS["wide"].hood_fraction) - math.tan(math.radians(2.5)) * SMALL[0] / 2
    assert check_truth_matches_pixels(renderer, [0, 60, 120], last_row=int(hood_top) - 5) > 60


def test_wide_camera_is_its_own_lens_and_mount_and_the_lane_meets_where_they_say():
    """A straight lane's lines (truth, undistorted) meet at the vanishing point the camera's pitch
    and yaw put it at, and the hood hides the bottom rows, the same in every frame."""
    spec = CAMERAS["wide"]
    renderer = _wide(drift_m=0.0)
    camera, h = renderer.camera, SMALL[1]
    assert camera.size == SMALL and not camera.is_ideal
    fx, cx, cy = camera.matrix[0, 0], camera.matrix[0, 2], camera.matrix[1, 2]
    pitch, yaw = math.radians(spec.pitch_deg), math.radians(spec.yaw_deg)
    expected = (cx - fx * math.tan(yaw) / math.cos(pitch), cy - fx * math.tan(pitch))
    first, later = renderer.frame(0), renderer.frame(20)
    lines = []
    for key in ("left_x", "right_x"):
        points = np.array([(x, row) for row, x in zip(first.truth["rows"], first.truth[key]) if x is not None])
        undistorted = camera.undistort_points(points)
        slope, intercept = np.polyfit(undistorted[:, 1], undistorted[:, 0], 1)  # straight once undistorted
        assert np.abs(np.polyval([slope, intercept], undistorted[:, 1]) - undistorted[:, 0]).max() < 0.05
        lines.append((slope, intercept))
    (s1, c1), (s2, c2) = lines
    row = (c2 - c1) / (s1 - s2)
    assert (s1 * row + c1, row) == pytest.approx(expected, abs=0.1)
    hood_top = round(h * (1 - spec.hood_fraction + spec.hood_sag))  # its lowest edge, at the sides
    hood = first.image[hood_top + 2:].astype(int) - later.image[hood_top + 2:].astype(int)
    road = first.image[hood_top - 60: hood_top - 10].astype(int) - later.image[hood_top - 60: hood_top - 10].astype(int)
    assert np.abs(hood).mean() < 0.3 * np.abs(road).mean()  # the road moves, the hood does not
    rows = first.truth["rows"]
    assert rows[0] % 10 == 0 and rows[-1] == h - 1  # on the grid telemetry and TuSimple sample
    assert first.truth["left_x"][-1] is None and first.truth["right_x"][-1] is None  # under the hood


def test_wide_camera_differs_from_the_udacity_mount():
    udacity = renderer_for(scenario("easy_straight", size=SMALL, **CLEAN), CONFIG).mount
    spec, mount = CAMERAS["wide"], _wide().mount
    assert mount.height_m == spec.height_m and abs(mount.height_m - udacity.height_m) > 0.2
    assert abs(mount.pitch_deg - udacity.pitch_deg) > 3 and abs(mount.yaw_deg - udacity.yaw_deg) > 3
    udacity_camera = camera_for(CONFIG, SMALL)
    wide = CAMERAS["wide"].model(SMALL)
    assert wide.matrix[0, 0] < 0.8 * udacity_camera.matrix[0, 0]
    assert not np.allclose(wide.dist, udacity_camera.dist)


def test_synth_command_with_a_camera_writes_its_calibration(tmp_path):
    from lanetrack_cli.cli import main

    video = tmp_path / "wide.mp4"
    assert main(["synth", "easy_straight", "--camera", "wide", "--size", "320x180", "--duration", "0.2",
                 "-o", str(video)]) == 0
    calibration = CameraModel.load(tmp_path / "wide.camera.json")
    assert np.allclose(calibration.scaled_to((320, 180)).matrix, CAMERAS["wide"].model((320, 180)).matrix)
    assert np.allclose(calibration.dist, CAMERAS["wide"].dist)
    assert len(read_records(tmp_path / "wide.truth.jsonl")) == 5
    assert main(["synth", "easy_straight", "--camera", "wide", "--size", "320x180", "--duration", "0.2",
                 "-o", str(video)]) == 1  # outputs exist: refused before rendering


def test_night_is_lit_by_the_headlights_and_the_dashboard_hides_the_lines():
    night = renderer_for(scenario("night", size=SMALL, **CLEAN), CONFIG).frame(0)
    day = renderer_for(scenario("night", size=SMALL, ambient_light=1.0, headlight_range_m=None, dashboard=False,
                                **CLEAN), CONFIG).frame(0)
    gray = night.image.astype(np.float64).mean(axis=2)
    assert gray[:60].max() < 12  # a black sky
    # the road in front of the car, lit: brighter near than far, and darker than by day
    near, far = gray[300:310, 400:440].mean(), gray[215:220, 330:350].mean()
    assert near > 3 * far and near < day.image[300:310, 400:440].mean()
    # the dashboard: dark, over the lower left, and the left line's truth is occluded there
    assert gray[-20:, :100].max() < 12
    rows = night.truth["rows"]
    hidden = [x for row, x in zip(rows, night.truth["left_x"]) if row > SMALL[1] - 30]
    seen = [x for row, x in zip(rows, day.truth["left_x"]) if row > SMALL[1] - 30]
    assert hidden and all(x is None for x in hidden) and all(x is not None for x in seen)
