"""Histogram/sliding-window and look-ahead search on drawn masks and real frames, and the metric
measurements derived from the fits."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from lanetrack.config import SearchConfig, ThresholdConfig, TrackingConfig
from lanetrack.frame import LinePixels
from lanetrack.geometry.measure import measure_lane, radius_from_curvature, signed_curvature
from lanetrack.stages.search import fit_line, line_bases, look_ahead_search, sliding_window_search
from lanetrack.stages.threshold import lane_mask
from tests.support.masks import draw_lane_mask

SCALE = 0.5
CANVAS_H = 720
WORK_SHAPE = (360, 640)
LEFT = np.array([1.2e-4, -0.12, 360.0])
RIGHT = np.array([1.2e-4, -0.12, 1000.0])


def test_sliding_windows_recover_known_polynomials():
    mask = draw_lane_mask(WORK_SHAPE, SCALE, [LEFT, RIGHT], dashed=(1,))
    result = sliding_window_search(mask, SCALE, SearchConfig(), CANVAS_H, 640)
    for fit, truth in ((result.left, LEFT), (result.right, RIGHT)):
        assert fit is not None
        y = np.linspace(0, CANVAS_H, 50)
        assert np.max(np.abs(np.polyval(fit.coeffs, y) - np.polyval(truth, y))) < 2.0
    assert len(result.windows) == 2 * SearchConfig().n_windows


def test_a_known_lane_width_starts_the_windows_on_the_line_not_on_a_wider_band():
    """A band of clutter left of a dashed line (a rail, a patch) outweighs the line in the
    histogram; a lane width known from the frames before makes the windows start on the line."""
    band = draw_lane_mask(WORK_SHAPE, SCALE, [np.array([0.0, 0.0, 200.0])], width_px=40)
    mask = cv2.max(band, draw_lane_mask(WORK_SHAPE, SCALE, [LEFT, RIGHT], dashed=(0,)))
    config = SearchConfig()
    bottom = float(np.polyval(LEFT, CANVAS_H)), float(np.polyval(RIGHT, CANVAS_H))
    alone = line_bases(mask, SCALE, config, 640)
    assert abs(alone[0] - 200) < 25  # the band's peak
    paired = line_bases(mask, SCALE, config, 640, lane_width_px=bottom[1] - bottom[0])
    assert abs(paired[0] - np.polyval(LEFT, 600)) < 40 and abs(paired[1] - np.polyval(RIGHT, 600)) < 40
    assert line_bases(mask, SCALE, config, 640, lane_width_px=bottom[1] - 200) == alone  # they are a lane apart


def test_look_ahead_follows_the_given_fits_and_ignores_far_pixels():
    rng = np.random.default_rng(1)
    mask = draw_lane_mask(WORK_SHAPE, SCALE, [LEFT, RIGHT], rng=rng, noise=0.002)
    shifted = [LEFT + [0, 0, 30], RIGHT - [0, 0, 30]]
    result = look_ahead_search(mask, SCALE, SearchConfig(), *shifted)
    assert result.method == "look_ahead"
    assert abs(result.left.coeffs[-1] - LEFT[2]) < 8 and abs(result.right.coeffs[-1] - RIGHT[2]) < 8
    margin = SearchConfig().look_ahead_margin
    assert np.all(np.abs(result.left_pixels.x - np.polyval(shifted[0], result.left_pixels.y)) < margin)


def test_fit_reports_its_rms_and_trims_a_blob():
    rng = np.random.default_rng(4)
    y = np.sort(rng.uniform(0, CANVAS_H, 4000)).astype(np.float32)
    x = (np.polyval(LEFT, y) + rng.normal(0, 3.0, len(y))).astype(np.float32)
    config = SearchConfig(min_fit_pixels=10)
    fit = fit_line(LinePixels(x, y), 1.0, config)
    weight = np.square(y / CANVAS_H)  # near rows count more (the canvas rows scaled to 0..1)
    direct = np.sqrt(np.average(np.square(x - np.polyval(fit.coeffs, y.astype(np.float64))), weights=weight))
    assert fit.residual_px == pytest.approx(direct, rel=1e-6)
    assert 2.5 < fit.residual_px < 3.5
    blob = (y > 500) & (y < 560)  # a shadow fragment 80 px beside the line
    x_blob = np.where(blob, x + 80, x).astype(np.float32)
    untrimmed = np.polyfit(y, x_blob, 2)
    trimmed = fit_line(LinePixels(x_blob, y), 1.0, config)
    assert np.sqrt(np.mean(np.square(x_blob - np.polyval(untrimmed, y)))) > SearchConfig().outlier_trigger_px
    rows = np.linspace(0, CANVAS_H, 50)
    assert np.max(np.abs(np.polyval(trimmed.coeffs, rows) - np.polyval(LEFT, rows))) < 3.0
    assert np.max(np.abs(np.polyval(untrimmed, rows) - np.polyval(LEFT, rows))) > 6.0
    # the trigger is a setting: above the blob's scatter, the blob stays in and bends the fit
    kept = fit_line(LinePixels(x_blob, y), 1.0, config.model_copy(update={"outlier_trigger_px": 1000.0}))
    assert np.max(np.abs(np.polyval(kept.coeffs, rows) - np.polyval(LEFT, rows))) > 6.0


def test_empty_mask_gives_no_fits():
    result = sliding_window_search(np.zeros(WORK_SHAPE, np.uint8), SCALE, SearchConfig(), CANVAS_H, 640)
    assert result.left is None and result.right is None


def test_pixels_on_two_rows_give_no_fit_not_an_error():
    # a 160x90 video's work mask is a few rows high: a line's pixels can lie on just two of them
    y = np.repeat(np.array([300.0, 620.0], np.float32), 40)
    x = np.tile(np.arange(400, 440, dtype=np.float32), 2)
    assert fit_line(LinePixels(x, y), 1 / 8, SearchConfig()) is None


@pytest.mark.parametrize("radius_m, direction", [(400.0, 1), (1000.0, -1)])
def test_circle_gives_its_radius_within_5_percent(radius_m, direction):
    xm, ym = 3.7 / 640, 0.0476
    rows = np.arange(CANVAS_H + 1)
    ahead_m = (CANVAS_H - rows) * ym
    center_x_m = 640 * xm + direction * radius_m  # center of curvature, beside the lane
    fits = []
    for lateral_m in (-1.85, 1.85):  # concentric arcs: the two lines of a 3.7 m lane
        arc_radius = radius_m - direction * lateral_m
        x_m = center_x_m - direction * np.sqrt(arc_radius**2 - ahead_m**2)
        fits.append(np.polyfit(rows, x_m / xm, 2))
    mask = draw_lane_mask(WORK_SHAPE, SCALE, fits)
    result = sliding_window_search(mask, SCALE, SearchConfig(), CANVAS_H, 640)
    m = measure_lane(result.left.coeffs, result.right.coeffs, (640, CANVAS_H // 2), CANVAS_H, xm, ym)
    assert m.radius_m == pytest.approx(radius_m, rel=0.05)
    assert np.sign(m.curvature_1pm) == direction
    assert m.lane_width_m == pytest.approx(3.7, abs=0.1)
    # one frame's cubic is least sure of its curvature at the view's edge (the tracker's filter
    # averages frames there), yet even at the bottom row it is within 20 %
    bottom = measure_lane(result.left.coeffs, result.right.coeffs, (640, CANVAS_H), CANVAS_H, xm, ym)
    assert bottom.radius_m == pytest.approx(radius_m, rel=0.2)


def test_measure_signs_and_straight_road():
    xm, ym = 3.7 / 640, 0.05
    straight_left, straight_right = np.array([0, 0, 320.0]), np.array([0, 0, 960.0])
    m = measure_lane(straight_left, straight_right, (700, 720), 720, xm, ym)
    assert m.offset_m == pytest.approx(60 * xm)  # vehicle right of the lane center: positive
    assert m.radius_m == radius_from_curvature(0.0) and m.curvature_1pm == 0
    assert signed_curvature(np.array([1e-4, -0.144, 0]), 720, xm, ym) > 0  # bends right


def test_real_frames_show_both_lines(udacity_images, udacity_birdseye):
    assert len(udacity_images) == 8
    config = SearchConfig()
    for path in udacity_images:
        mask = lane_mask(udacity_birdseye.warp(cv2.imread(str(path))), ThresholdConfig(),
                         scale=udacity_birdseye.work_scale)
        result = sliding_window_search(mask, udacity_birdseye.work_scale, config, CANVAS_H, 640)
        assert result.left is not None and result.right is not None, path.name
        m = measure_lane(result.left.coeffs, result.right.coeffs, udacity_birdseye.vehicle_point, CANVAS_H,
                         udacity_birdseye.xm_per_px, udacity_birdseye.ym_per_px)
        assert 3.0 < m.lane_width_m < 4.4, path.name
        assert m.width_spread_m < TrackingConfig().max_width_change_m, path.name  # passes the parallel check
