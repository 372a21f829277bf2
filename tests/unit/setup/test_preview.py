"""`lanetrack setup`'s preview: a legend of its colours below the pictures, and a frame of a
straight stretch, where its check (the lane runs straight up) can be made."""

from __future__ import annotations

import numpy as np

from lanetrack.setup.camera_setup import LEGEND, LEGEND_LINE_PX, legend_strip, straightest_frame


def _has(strip: np.ndarray, color: tuple[int, int, int]) -> bool:
    return bool(np.all(strip == color, axis=2).sum() > 100)  # a swatch, not a few anti-aliased pixels


def test_the_legend_shows_every_colour_and_wraps_to_the_width():
    wide, narrow = legend_strip(1920), legend_strip(640)
    for color, _ in LEGEND:
        if color is not None:
            assert _has(wide, color) and _has(narrow, color)
    assert wide.shape[1] == 1920 and narrow.shape[1] == 640
    assert narrow.shape[0] >= wide.shape[0] + 2 * LEGEND_LINE_PX  # more lines, none cut off


def test_the_preview_frame_is_a_straight_stretch_with_many_lane_segments():
    def found(x: float, inliers: int) -> tuple[np.ndarray, np.ndarray]:
        return np.array([x, 200.0]), np.arange(20) < inliers

    # frame 2 has the most segments but is in a curve (its vanishing point 260 px aside); frame 3
    # has none, frame 4 is straight but has few; frame 1 is straight with more than half of the most
    per_frame = [found(700, 10), found(642, 7), found(900, 12), None, found(640, 2)]
    assert straightest_frame(per_frame, 640.0) == 1
    assert straightest_frame([None, None], 640.0) == 0
