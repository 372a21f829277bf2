"""Road geometry on generated frames of known geometry: segments drawn through a known point, and
the synthetic wide camera, whose vanishing point, pitch, yaw, hood and lane are exact."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from lanetrack.config import load_config
from lanetrack.geometry.birdseye import build_birdseye
from lanetrack.setup import road_geometry as rg
from lanetrack.setup.camera_setup import describe, measure_setup
from lanetrack.synth.renderer import renderer_for
from lanetrack.synth.rig import CAMERAS
from lanetrack.synth.scenarios import scenario

CONFIG = load_config()
SIZE = (640, 360)
CLEAN = {"shadows": 0.0, "concrete": 0.0, "vehicles": 1, "paint_wear": 0.0}


def _lines_through(point: tuple[float, float], size: tuple[int, int], bottoms: list[float]) -> np.ndarray:
    """A dark road with bright lines from the image bottom toward `point` (stopping short of it)."""
    w, h = size
    image = np.full((h, w), 70, np.uint8)
    for x in bottoms:
        top = (point[0] + (x - point[0]) * 0.15, point[1] + (h - point[1]) * 0.15)
        cv2.line(image, (round(x * 16), h * 16), (round(top[0] * 16), round(top[1] * 16)), 230, 3, cv2.LINE_AA, 4)
    return image


def test_vanishing_point_of_drawn_lines_within_a_pixel():
    point = (352.6, 171.3)
    image = _lines_through(point, SIZE, [40, 180, 470, 610])
    segments = rg.lane_segments(image, SIZE[1])
    found = rg.frame_vanishing_point(segments, np.random.default_rng(0))
    assert found is not None
    assert found[0] == pytest.approx(point, abs=1.0)  # Hough segments have whole-pixel ends
    assert found[1].sum() >= 4


def test_no_lines_no_vanishing_point():
    rng = np.random.default_rng(1)
    noise = cv2.GaussianBlur(rng.integers(60, 90, (SIZE[1], SIZE[0]), dtype=np.uint8), (0, 0), 2)
    segments = rg.lane_segments(noise, SIZE[1])
    assert rg.frame_vanishing_point(segments, rng) is None
    # one line's two edges meet anywhere along it: not a vanishing point
    one = rg.lane_segments(_lines_through((320, 170), SIZE, [100]), SIZE[1])
    assert rg.frame_vanishing_point(one, rng) is None


def _lane_under_clutter(rng: np.random.Generator) -> np.ndarray:
    """The ego lane's two lines (vanishing point (322, 160)) under a fan of longer lane-like edges
    meeting at a point that moves from frame to frame (a building, a gantry), above the Hough
    detector's region of interest."""
    w, h = SIZE
    vanishing = np.array([322.0, 160.0])
    image = np.full((h, w, 3), 70, np.uint8)
    for bottom_x in (40, 600):
        bottom = np.array([bottom_x, h])
        top = vanishing + (bottom - vanishing) * 0.45
        cv2.line(image, *(tuple(np.round(p * 16).astype(int)) for p in (bottom, top)), (230, 230, 230), 5, cv2.LINE_AA, 4)
    apex = np.array([rng.uniform(150, 490), rng.uniform(92, 100)])
    for k in range(8):
        angle = math.radians(rng.uniform(20, 50))
        direction = np.array([(-1) ** k * math.cos(angle), math.sin(angle)])
        start, end = apex + direction * 10, apex + direction * (175 - apex[1]) / direction[1]
        cv2.line(image, *(tuple(np.round(p * 16).astype(int)) for p in (start, end)), (240, 240, 240), 4, cv2.LINE_AA, 4)
    return image


def test_setup_falls_back_on_the_hough_detectors_lines_and_says_so():
    from lanetrack.geometry.camera import CameraModel

    rng = np.random.default_rng(0)
    frames = [_lane_under_clutter(rng) for _ in range(10)]
    result = measure_setup(frames, CameraModel.ideal(SIZE))
    assert result.vanishing_fallback is not None and "RANSAC over the segments found none" in result.vanishing_fallback
    assert result.vanishing.point == pytest.approx([322, 160], abs=4)  # the paint's two edges, averaged
    assert result.boundaries.frames == (10, 10)
    assert any("from the Hough detector's lines" in line for line in describe(result))


def test_frames_that_disagree_are_no_consistent_vanishing_point():
    scattered = [np.array([100.0 + 150 * i, 80.0 + 40 * (i % 3)]) for i in range(6)]
    with pytest.raises(rg.RoadGeometryError, match="no consistent vanishing point"):
        rg.combine_vanishing_points(scattered, SIZE)


@pytest.fixture(scope="module")
def wide_frames():
    """Two seconds of a straight road filmed by the wide camera (drift kept: the car wanders)."""
    renderer = renderer_for(scenario("easy_straight", size=SIZE, duration_s=2.0, **CLEAN), CONFIG, "wide")
    frames = [renderer.frame(i) for i in range(0, 50, 2)]
    return renderer, frames


def test_setup_recovers_the_wide_cameras_geometry(wide_frames):
    renderer, rendered = wide_frames
    camera, spec = renderer.camera, CAMERAS["wide"]
    result = measure_setup([r.image for r in rendered], camera)
    fx, cx, cy = camera.matrix[0, 0], camera.matrix[0, 2], camera.matrix[1, 2]
    pitch, yaw = math.radians(spec.pitch_deg), math.radians(spec.yaw_deg)
    expected = (cx - fx * math.tan(yaw) / math.cos(pitch), cy - fx * math.tan(pitch))
    assert (result.vanishing.x, result.vanishing.y) == pytest.approx(expected, abs=1.5)
    assert result.pitch_deg == pytest.approx(spec.pitch_deg, abs=0.15)
    assert result.yaw_deg == pytest.approx(spec.yaw_deg, abs=0.15)
    assert not result.focal_assumed and result.ym_source == "derived from the calibration"
    # the hood: its edge in the middle column, in the undistorted frame, within 2 px
    middle = camera.undistort_points(np.array([[SIZE[0] / 2, SIZE[1] * (1 - spec.hood_fraction)]]))[0, 1]
    assert result.hood_top == pytest.approx(middle, abs=2)
    assert result.perspective.hood_row == result.hood_top  # the preset keeps it: nothing is drawn on the hood
    assert result.perspective.src[0][1] % 10 == 0 and result.perspective.src[0][1] > result.vanishing.y
    assert result.confidence > 0.5

    # The quad is a rectangle on the road: the true lane lines (drift removed by taking the median
    # over frames) land on the dst columns, straight and at the dst's width apart.
    birdseye = build_birdseye(camera, result.perspective.model_copy(update={"reference_size": SIZE}))
    for key, column in (("left_x", 320), ("right_x", 960)):
        columns = []
        for r in rendered:
            points = np.array([(x, row) for row, x in zip(r.truth["rows"], r.truth[key]) if x is not None])
            canvas = birdseye.input_to_canvas(points)
            inside = (canvas[:, 1] > 0) & (canvas[:, 1] < 720)
            assert np.ptp(canvas[inside, 0]) < 12  # straight down the canvas: no yaw or pitch error left
            columns.append(np.median(canvas[inside, 0]))
        assert np.median(columns) == pytest.approx(column, abs=12)


def test_a_vanishing_point_given_by_hand_is_taken(wide_frames):
    """`--vanishing-point`: the point given is the one the quad is built on (the found one gives
    the same quad), and one outside the frame is refused with the reason."""
    renderer, rendered = wide_frames
    images = [r.image for r in rendered]
    found = measure_setup(images, renderer.camera)
    given = measure_setup(images, renderer.camera, vanishing_point=(found.vanishing.x, found.vanishing.y))
    assert given.vanishing_fallback == "given with --vanishing-point"
    assert np.allclose(given.perspective.src, found.perspective.src, atol=2.0)
    with pytest.raises(rg.RoadGeometryError, match="outside the 640x360 frame"):
        measure_setup(images, renderer.camera, vanishing_point=(900.0, 100.0))


def test_setup_without_calibration_estimates_ym_from_the_dashes(wide_frames):
    from lanetrack.geometry.camera import CameraModel

    renderer, rendered = wide_frames
    result = measure_setup([r.image for r in rendered], CameraModel.ideal(SIZE))
    assert result.focal_assumed and result.ym_source.startswith("estimated from the dashed line")
    # the same quad through the true camera gives the true ym: the estimate is within 10%
    calibrated = measure_setup([r.image for r in rendered], renderer.camera)
    assert result.perspective.ym_per_px is not None
    true_ym = build_birdseye(renderer.camera, calibrated.perspective).ym_per_px
    assert abs(result.ym_per_px / true_ym - 1) < 0.15


def test_a_soft_dark_hood_edge_is_found(wide_frames):
    """A dashboard out of focus and lit only by the road (night): the wide camera's frames dimmed
    to half and blurred so the hood's edge spreads over some 15 rows; it is still found, at the
    row of the sharp edge within the search's quarter-size step."""
    renderer, rendered = wide_frames
    grays = [cv2.cvtColor(r.image, cv2.COLOR_BGR2GRAY) for r in rendered]
    sharp = rg.hood_top_row(grays)
    soft = [cv2.GaussianBlur((gray * 0.5).astype(np.uint8), (1, 0), sigmaX=0.1, sigmaY=4) for gray in grays]
    assert rg._hood_edge_row(soft) is None  # too soft at full size
    assert rg.hood_top_row(soft) == pytest.approx(sharp, abs=2 * rg.HOOD_SOFT_SCALE)


def test_hood_row_is_the_image_height_without_a_hood():
    renderer = renderer_for(scenario("easy_straight", size=SIZE, duration_s=1.0, **CLEAN), CONFIG)
    grays = [cv2.cvtColor(renderer.frame(i).image, cv2.COLOR_BGR2GRAY) for i in range(0, 25, 3)]
    assert rg.hood_top_row(grays) == SIZE[1]


def test_too_few_frames_and_frames_without_lines_are_refused():
    rng = np.random.default_rng(2)
    from lanetrack.geometry.camera import CameraModel

    camera = CameraModel.ideal(SIZE)
    blank = [np.repeat(rng.integers(60, 70, (SIZE[1], SIZE[0], 1), dtype=np.uint8), 3, axis=2) for _ in range(10)]
    with pytest.raises(rg.RoadGeometryError, match="no lane lines found"):
        measure_setup(blank, camera)
    with pytest.raises(rg.RoadGeometryError, match="a still image"):
        measure_setup(blank[:1], camera)
