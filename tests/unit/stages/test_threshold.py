"""The color/gradient mask on drawn bird's-eye roads and on real frames."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from lanetrack.config import ThresholdConfig
from lanetrack.stages.threshold import (
    bright_mask,
    gradient_mask,
    lane_mask,
    light_gain,
    narrow_runs,
    ridge_mask,
    yellow_mask,
)

YELLOW, WHITE, ASPHALT = (0, 190, 230), (235, 235, 235), (95, 95, 95)


def drawn_road(seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """A 640x360 bird's-eye road with a yellow and a white line, plus where the paint is."""
    rng = np.random.default_rng(seed)
    image = np.clip(rng.normal(ASPHALT[0], 8, (360, 640, 3)), 0, 255).astype(np.uint8)
    paint = np.zeros((360, 640), np.uint8)
    for x, color in ((160, YELLOW), (480, WHITE)):
        cv2.rectangle(image, (x - 4, 0), (x + 4, 359), color, -1)
        cv2.rectangle(paint, (x - 4, 0), (x + 4, 359), 255, -1)
    return cv2.GaussianBlur(image, (3, 3), 0), paint


def test_mask_covers_paint_and_not_asphalt():
    image, paint = drawn_road()
    mask = lane_mask(image, ThresholdConfig(), scale=0.5)
    assert set(np.unique(mask)) <= {0, 255}
    on_paint = mask[paint > 0].mean() / 255
    away = cv2.dilate(paint, np.ones((1, 31), np.uint8)) == 0
    assert on_paint > 0.9
    assert mask[away].mean() / 255 < 0.01


def test_color_tests_separate_yellow_and_white():
    image, _ = drawn_road()
    yellow = yellow_mask(image, ThresholdConfig())
    assert yellow[:, 157:164].mean() > 200 and yellow[:, 470:490].mean() < 10
    bright = bright_mask(cv2.cvtColor(image, cv2.COLOR_BGR2HLS), ThresholdConfig())
    assert bright[:, 477:484].mean() > 200 and bright[:, 200:440].mean() < 1


def test_pale_concrete_and_dark_seams_are_not_ridges():
    lightness = np.full((50, 200), 200, np.uint8)  # pale concrete: bright, but no stripe
    lightness[:, 60:64] = 120  # dark tar seam
    lightness[:, 140:150] = 235  # a painted line on the concrete
    ridge = ridge_mask(lightness, ThresholdConfig(), 0.5)
    assert ridge[:, 140:150].all()
    assert not ridge[:, :130].any()


def test_a_pale_strip_wider_than_paint_is_not_a_ridge_but_paint_on_it_is():
    """Bird's-eye lightness at the preset's work scale (0.5: 1 px = 1.16 cm): a strip of pale
    surfacing 0.45 m wide beside a dark tar seam, a 0.15 m line, and a 0.15 m line painted on a
    0.9 m pale strip. The strip is lighter than the road on both sides, as paint is."""
    rng = np.random.default_rng(3)
    lightness = np.full((120, 640), 100.0)
    lightness[:, 195:200] = 55  # the seam
    lightness[:, 200:239] = 150  # the pale strip, 39 px
    lightness[:, 400:413] = 220  # a line, 13 px
    lightness[:, 480:560] = 150  # a wider pale strip
    lightness[:, 514:527] = 220  # and a line on it
    lightness = cv2.GaussianBlur(np.clip(lightness + rng.normal(0, 3, lightness.shape), 0, 255).astype(np.uint8), (3, 3), 0)
    ridge = ridge_mask(lightness, ThresholdConfig(), 0.5) > 0
    assert not ridge[:, 190:250].any()
    assert ridge[:, 401:412].mean() > 0.95
    assert ridge[:, 518:523].mean() > 0.95  # its middle: beside the strip, its edges do not stand out
    assert not ridge[:, 470:512].any() and not ridge[:, 529:570].any()


def night_road() -> np.ndarray:
    """A bird's-eye road by night at the work scale (0.5): lit by headlights near the car (the
    bottom rows, asphalt L 30) and barely far away (the top rows, L 12). A white line 0.2 m wide,
    retroreflective and blurred by the long exposure to about 0.35 m, stands 3 times as light as
    the road; a strip of pale surfacing 0.45 m wide is 1.5 times as light."""
    rng = np.random.default_rng(5)
    lightness = np.full((240, 640), 30.0)
    lightness[:, 400:417] = 150
    lightness[:, 200:239] = 45
    lightness[:120] *= 0.4
    lightness = cv2.GaussianBlur(lightness, (0, 0), 10) + rng.normal(0, 2, lightness.shape)
    return cv2.cvtColor(np.clip(lightness, 0, 255).astype(np.uint8), cv2.COLOR_GRAY2BGR)


def test_thresholds_follow_the_frames_light():
    road = night_road()
    lightness = cv2.cvtColor(road, cv2.COLOR_BGR2HLS)[..., 1]
    assert light_gain(lightness, ThresholdConfig()) == pytest.approx(20 / 70, abs=1 / 16)
    assert light_gain(cv2.add(lightness, 80), ThresholdConfig()) == 1.0
    mask = lane_mask(road, ThresholdConfig(), scale=0.5) > 0
    assert mask[120:, 405:412].mean() > 0.8 and mask[:120, 405:412].mean() > 0.8  # near and far
    assert mask[:, 180:260].mean() < 0.002  # the pale strip: a stray pixel or two
    # thresholds fixed at daylight's: the blurred line's middle is taken for a pale band
    fixed = lane_mask(road, ThresholdConfig(daylight_road_lightness=1), scale=0.5) > 0
    assert fixed[120:, 405:412].mean() < 0.5


def test_gradient_needs_vertical_edges():
    horizontal = np.full((100, 100), 90, np.uint8)
    horizontal[50:] = 220
    mask = gradient_mask(horizontal, ThresholdConfig())
    assert mask.max() == 0
    assert gradient_mask(np.ascontiguousarray(horizontal.T), ThresholdConfig()).max() == 255


def test_input_is_checked_and_not_modified():
    image, _ = drawn_road()
    copy = image.copy()
    lane_mask(image, ThresholdConfig())
    assert np.array_equal(image, copy)
    with pytest.raises(ValueError, match="BGR uint8"):
        lane_mask(image[..., 0], ThresholdConfig())


def test_real_frames_give_a_sparse_mask_with_both_sides(udacity_images, udacity_birdseye):
    for path in udacity_images:
        mask = lane_mask(udacity_birdseye.warp(cv2.imread(str(path))), ThresholdConfig(),
                         scale=udacity_birdseye.work_scale)
        histogram = mask.sum(axis=0) / 255
        center = mask.shape[1] // 2
        assert histogram[:center].max() > 40 and histogram[center:].max() > 40, path.name
        assert mask.mean() / 255 < 0.15, path.name


@pytest.mark.slow
def test_yellow_saturation_floor_is_exact():
    """The prefilter table must hold for every 8-bit color with this OpenCV."""
    from lanetrack.stages.threshold import YELLOW_SATURATION_FLOOR

    codes = np.arange(2**24, dtype=np.uint32)
    bgr = np.stack([(codes >> 16) & 255, (codes >> 8) & 255, codes & 255], -1).astype(np.uint8)
    bgr = bgr.reshape(4096, 4096, 3)
    lab_b = cv2.cvtColor(bgr, cv2.COLOR_BGR2LAB)[..., 2].ravel()
    saturation = cv2.cvtColor(bgr, cv2.COLOR_BGR2HLS)[..., 2].ravel()
    least = np.full(256, 255, np.int32)
    np.minimum.at(least, lab_b, saturation)
    floor = np.minimum.accumulate(least[::-1])[::-1]
    assert not floor[:128].any()
    assert tuple(int(v) for v in floor[128:]) == YELLOW_SATURATION_FLOOR


def test_yellow_prefilter_matches_full_conversion(road_images, udacity_birdseye):
    random_colors = np.random.default_rng(0).integers(0, 256, (512, 512, 3), dtype=np.uint8)
    yellow = []
    for index, image in enumerate([random_colors, *(udacity_birdseye.warp(frame) for frame in road_images)]):
        full = cv2.inRange(cv2.cvtColor(image, cv2.COLOR_BGR2LAB)[..., 2], 150, 255)
        assert np.array_equal(yellow_mask(image, ThresholdConfig()), full), index
        yellow.append(bool(full.any()))
    assert yellow[0] and any(yellow[1:])  # there was yellow for the prefilter to keep


@pytest.mark.parametrize("seed", range(4))
def test_narrow_runs_equal_a_horizontal_opening(seed: int) -> None:
    """Dropping wide runs from the pixel list gives what a morphological opening of the whole
    mask removes, at the image's edges too."""
    rng = np.random.default_rng(seed)
    mask = np.zeros((60, 200), np.uint8)
    for _ in range(120):  # runs of every length, some touching the left or right edge
        row, start, length = rng.integers(0, 60), rng.integers(-20, 200), rng.integers(1, 60)
        mask[row, max(start, 0) : start + length] = 255
    mask[5] = 255  # a full row
    config, scale = ThresholdConfig(), 0.5
    width = max(3, round(config.max_line_width * scale) | 1)
    wide = cv2.morphologyEx(mask, cv2.MORPH_OPEN, cv2.getStructuringElement(cv2.MORPH_RECT, (width, 1)))
    flat = np.flatnonzero(mask)
    expected = np.flatnonzero(cv2.subtract(mask, wide))
    assert 0 < len(expected) < len(flat)
    assert np.array_equal(narrow_runs(flat, mask.shape[1], config, scale), expected)
    assert len(narrow_runs(flat[:0], mask.shape[1], config, scale)) == 0
