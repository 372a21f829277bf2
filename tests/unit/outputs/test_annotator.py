"""Overlay drawing: the lane area lands where the lane is, text says what it should, the
mini-map shows the search."""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np
import pytest

from lanetrack.config import SAMPLE_VIDEO, OverlayConfig, PerspectiveConfig, SearchConfig, load_config
from lanetrack.engine.loop import results
from lanetrack.engine.pipeline import Pipeline
from lanetrack.engine.session import track
from lanetrack.frame import LaneEstimate
from lanetrack.geometry.birdseye import build_birdseye
from lanetrack.geometry.camera import CameraModel, camera_for
from lanetrack.geometry.measure import measure_lane
from lanetrack.io.video import VideoInfo
from lanetrack.outputs.annotator import (
    HUD_PANEL_DIM,
    Hud,
    LaneAnnotator,
    boundary_curves,
    describe_offset,
    describe_radius,
    draw_lane,
    fill_lane,
    hud_lines,
    minimap,
    place_minimap,
)
from lanetrack.sources.files import frames_in_memory
from lanetrack.stages.search import sliding_window_search
from tests.support.masks import draw_lane_mask

LEFT, RIGHT = np.array([0.0, 0.0, 0.0, 320.0]), np.array([0.0, 0.0, 0.0, 960.0])  # the tracker's cubics


def estimate(left=LEFT, right=RIGHT) -> LaneEstimate:
    return LaneEstimate("look_ahead", left, right, None, 1.0, (True, True))


def test_fill_blends_only_inside_the_polygon():
    image = np.full((100, 200, 3), 100, np.uint8)
    polygon = np.array([[50, 20], [150, 20], [150, 80], [50, 80]], np.float64)
    fill_lane(image, polygon, (0, 200, 0), 0.5)
    assert tuple(image[50, 100]) == (50, 150, 50)
    assert tuple(image[5, 5]) == (100, 100, 100) and tuple(image[50, 170]) == (100, 100, 100)


def test_lane_area_is_drawn_between_the_projected_boundaries(udacity_birdseye):
    frame = np.full((720, 1280, 3), 90, np.uint8)
    left, right = boundary_curves(udacity_birdseye, LEFT, RIGHT, "input")
    draw_lane(frame, left, right, OverlayConfig())
    center_bottom = udacity_birdseye.canvas_to_input(np.array([[640.0, 700.0]]))[0].astype(int)
    outside = udacity_birdseye.canvas_to_input(np.array([[100.0, 700.0]]))[0].astype(int)
    b, g, r = frame[center_bottom[1], center_bottom[0]]
    assert g > b + 40 and g > r + 40  # green inside the lane
    assert tuple(frame[outside[1], max(outside[0], 0)]) == (90, 90, 90)
    assert tuple(frame[300, 640]) == (90, 90, 90)  # above the quad: untouched


def test_an_uncertain_lane_is_an_outline(udacity_birdseye):
    """Below the confidence the tracker trusts, the lane is its two boundaries, not the green
    area, and the HUD says it is uncertain."""
    frame = np.full((720, 1280, 3), 90, np.uint8)
    left, right = boundary_curves(udacity_birdseye, LEFT, RIGHT, "input")
    draw_lane(frame, left, right, OverlayConfig(), solid=False)
    center_bottom = udacity_birdseye.canvas_to_input(np.array([[640.0, 700.0]]))[0].astype(int)
    assert tuple(frame[center_bottom[1], center_bottom[0]]) == (90, 90, 90)  # no fill
    on_left = np.round(left[len(left) // 2]).astype(int)
    assert tuple(frame[on_left[1], on_left[0]]) != (90, 90, 90)  # the boundary is drawn
    measurement = measure_lane(LEFT, RIGHT, udacity_birdseye.vehicle_point, 720, udacity_birdseye.xm_per_px,
                               udacity_birdseye.ym_per_px)
    unsure = LaneEstimate("look_ahead", LEFT, RIGHT, measurement, 0.2, (True, True), confident=False)
    assert any("UNCERTAIN" in text for text, _ in hud_lines(unsure, None))
    assert not any("UNCERTAIN" in text for text, _ in hud_lines(replace(unsure, confident=True), None))


def test_nothing_is_drawn_below_the_hood():
    """With `perspective.hood_row` set (by setup), the lane stops at the hood's row, scaled to
    the input; the boundaries the telemetry samples still reach below it."""
    from lanetrack.config import LanetrackConfig
    from lanetrack.frame import FrameResult

    camera = CameraModel.ideal((640, 360))
    perspective = PerspectiveConfig(ym_per_px=0.04, hood_row=660)
    birdseye = build_birdseye(camera, perspective)
    curves = boundary_curves(birdseye, LEFT, RIGHT, "input")
    assert curves[0][:, 1].max() > 340  # the telemetry's boundaries are not cut
    measurement = measure_lane(LEFT, RIGHT, birdseye.vehicle_point, 720, birdseye.xm_per_px, birdseye.ym_per_px)
    lane = LaneEstimate("look_ahead", LEFT, RIGHT, measurement, 1.0, (True, True))
    frame = np.full((360, 640, 3), 90, np.uint8)
    result = FrameResult(index=0, time_s=0.0, arrival_s=0.0, frame=frame, mask=np.zeros((360, 640), np.uint8),
                         search=sliding_window_search(np.zeros((360, 640), np.uint8), 0.5, SearchConfig(), 720, 640),
                         lane=lane, boundaries=curves, rows=np.array([300]), left_x=[None], right_x=[None],
                         timings_ms={})
    config = LanetrackConfig(perspective=perspective, overlay=OverlayConfig(hud=False, minimap=False))
    drawn = LaneAnnotator(config, birdseye).annotate(frame, result)
    changed_rows = np.flatnonzero(np.any(drawn != 90, axis=(1, 2)))
    assert changed_rows.max() <= 660 * 360 / 720 + 4 and changed_rows.min() < 300


def test_boundaries_follow_the_lens(udacity_birdseye):
    """A straight road line (the next lane's, toward the image corner) stays straight in the
    undistorted image and bends in the input image, as the barrel distortion bends it."""
    far_left = np.array([0.0, 0.0, 0.0, 0.0])

    def bend(points: np.ndarray) -> float:
        inside = points[(points[:, 1] > 470) & (points[:, 1] < 715)]
        fit = np.polyfit(inside[:, 1], inside[:, 0], 1)
        return float(np.abs(np.polyval(fit, inside[:, 1]) - inside[:, 0]).max())

    assert bend(boundary_curves(udacity_birdseye, far_left, RIGHT, "undistorted")[0]) < 0.01
    assert bend(boundary_curves(udacity_birdseye, far_left, RIGHT, "input")[0]) > 3.0


def test_text():
    assert describe_offset(-0.21) == "0.21 m left of center"
    assert describe_offset(0.4) == "0.40 m right of center"
    assert describe_radius(950, -0.001) == "950 m left" and describe_radius(50_000, 0.0) == "straight"


def measured(left_c: float) -> LaneEstimate:
    """A detected lane whose left line is at canvas x `left_c` (so the HUD's numbers differ)."""
    left = np.array([0.0, 0.0, 0.0, left_c])
    return LaneEstimate("look_ahead", left, RIGHT, measure_lane(left, RIGHT, (640.0, 700.0), 720, 0.0058, 0.048),
                        1.0, (True, True))


def hud_text(image: np.ndarray) -> np.ndarray:
    """Where the HUD panel holds text (brighter than the darkened mid-grey background)."""
    return image[:150, :520].max(axis=2) > 200


def test_hud_is_text_on_a_darkened_panel():
    image = np.full((720, 1280, 3), 200, np.uint8)
    Hud(refresh_frames=1).draw(image, measured(320.0), 87.0)
    panel, text = image[:150, :520], hud_text(image)
    assert 0.02 < text.mean() < 0.5
    dimmed = np.all(panel == round(200 * HUD_PANEL_DIM), axis=2)
    assert dimmed.mean() > 0.6 and dimmed[10, 510]  # the background, a corner without text
    assert np.all(image[200:] == 200) and np.all(image[:, 600:] == 200)


def test_the_hud_keeps_its_share_of_a_narrow_frame():
    widths = {}
    for width, height in ((1280, 720), (960, 540), (640, 360)):
        image = np.full((height, width, 3), 200, np.uint8)
        Hud(refresh_frames=1).draw(image, measured(320.0), None)
        widths[width] = int(np.nonzero(np.any(image != 200, axis=(0, 2)))[0].max()) / width
    assert widths[1280] == pytest.approx(widths[960], abs=0.01) == pytest.approx(widths[640], abs=0.01)
    assert widths[960] < 0.42  # it covered 54% of a 960x540 frame


def test_hud_numbers_refresh_every_n_frames_and_status_at_once():
    hud, drawn = Hud(refresh_frames=3), []
    for frame_index, left_c in enumerate((320.0, 300.0, 280.0, 260.0)):
        image = np.full((720, 1280, 3), 100, np.uint8)
        hud.draw(image, measured(left_c), 50.0 + frame_index)
        drawn.append(hud_text(image))
    assert np.array_equal(drawn[0], drawn[1]) and np.array_equal(drawn[1], drawn[2])
    assert not np.array_equal(drawn[2], drawn[3])  # the 4th frame shows the new numbers
    lost = np.full((720, 1280, 3), 100, np.uint8)
    hud.draw(lost, LaneEstimate("none", None, None, None, 0.0, (False, False)), 54.0)
    assert hud_text(lost)[100:].sum() < hud_text(lost)[:100].sum() / 10  # two short lines, no longer four


def test_hud_shows_dropped_frames_at_once_on_the_fps_line():
    hud, drawn = Hud(refresh_frames=5), []
    for dropped in (0, 0, 3):  # the count appears on the next frame, not at the next refresh
        image = np.full((720, 1280, 3), 100, np.uint8)
        hud.draw(image, measured(320.0), 25.0, dropped)
        drawn.append(hud_text(image))
    assert np.array_equal(drawn[0], drawn[1])
    def line_end(text: np.ndarray) -> int:  # the rightmost text column of the fourth line, the FPS
        return int(np.nonzero(text[125:150].any(axis=0))[0].max())

    assert line_end(drawn[2]) > line_end(drawn[1]) + 100  # "25 FPS" became "25 FPS  3 dropped"
    assert np.array_equal(drawn[2][:100], drawn[1][:100])


def test_the_hud_draws_the_machine_fps_only_when_asked(udacity_images, udacity_config):
    frame = cv2.imread(str(udacity_images[0]))
    pipeline = Pipeline(udacity_config, VideoInfo(1280, 720, 25.0))
    [result] = results(frames_in_memory([frame], 25.0), pipeline, needs=frozenset())
    drawn = [LaneAnnotator(udacity_config, pipeline.birdseye).annotate(frame, replace(result, fps=fps))
             for fps in (25.0, 90.0)]
    assert np.array_equal(*drawn)  # the default: no machine figure, the same frame at any pace
    with_fps = load_config("udacity", ["overlay.hud_fps=true"])
    drawn = [LaneAnnotator(with_fps, pipeline.birdseye).annotate(frame, replace(result, fps=fps))
             for fps in (25.0, 90.0)]
    assert not np.array_equal(*drawn)


def test_minimap_shows_windows_and_fits():
    birdseye = build_birdseye(CameraModel.ideal((1280, 720)), PerspectiveConfig(ym_per_px=0.0476))
    mask = draw_lane_mask((360, 640), 0.5, [LEFT, RIGHT])
    search = sliding_window_search(mask, 0.5, SearchConfig(), 720, 640)
    view = minimap(mask, birdseye, search, estimate(), 320)
    assert view.shape == (180, 320, 3)
    assert (np.all(view == (0, 255, 0), axis=2)).sum() > 100  # window outlines
    assert (np.all(view == (0, 255, 255), axis=2)).sum() > 100  # filtered fits
    reduced = cv2.resize(mask, (320, 180), interpolation=cv2.INTER_AREA) > 0
    for color in ((255, 80, 0), (0, 80, 255)):  # each line's search pixels, only where the mask is
        colored = np.all(view == color, axis=2)
        assert colored.sum() > 100 and reduced[colored].all()
    frame = np.zeros((720, 1280, 3), np.uint8)
    place_minimap(frame, view)
    assert frame[16:196, 1280 - 16 - 320 : 1280 - 16].any() and not frame[400:].any()


def test_annotator_draws_a_real_frame_without_touching_it(udacity_images, udacity_config):
    frame = cv2.imread(str(udacity_images[0]))
    frame.flags.writeable = False  # decoded frames are read-only
    pipeline = Pipeline(udacity_config, VideoInfo(1280, 720, 25.0))
    [result] = results(frames_in_memory([frame], 25.0), pipeline, LaneAnnotator(udacity_config, pipeline.birdseye))
    assert result.lane.detected and result.minimap is not None
    assert np.array_equal(result.annotated, LaneAnnotator(udacity_config, pipeline.birdseye).annotate(frame, result))
    changed = np.any(result.annotated != frame, axis=2)
    assert 0.05 < changed.mean() < 0.6
    assert not changed[300, 640]  # the sky above the lane


def test_undistorted_canvas_draws_on_the_undistorted_frame():
    """overlay.canvas = "undistorted": the output is the undistorted frame with the lane on it
    (the default draws on the input frame as it is)."""
    plain = ["overlay.hud=false", "overlay.minimap=false"]
    (on_input,) = track(SAMPLE_VIDEO, load_config("udacity", plain), frames=1, annotate=True)
    undistorted_config = load_config("udacity", [*plain, "overlay.canvas=undistorted"])
    (on_undistorted,) = track(SAMPLE_VIDEO, undistorted_config, frames=1, annotate=True)
    frame = on_input.frame
    undistorted = cv2.remap(frame, *camera_for(undistorted_config, (1280, 720)).undistort_maps(), cv2.INTER_LINEAR)
    above_lane = slice(0, 440)  # the quad's top is row 460
    assert np.array_equal(on_undistorted.annotated[above_lane], undistorted[above_lane])
    assert np.array_equal(on_input.annotated[above_lane], frame[above_lane])
    assert np.abs(undistorted[above_lane].astype(int) - frame[above_lane]).mean() > 1  # the lens shows
    for result in (on_input, on_undistorted):  # the lane is drawn in both, in front of the car
        b, g, r = result.annotated[680, 640].astype(int)
        assert g > b + 40 and g > r + 40
