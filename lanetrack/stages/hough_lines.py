"""Straight lane lines in the camera image: brightness, Canny edges in a region of interest, and
probabilistic Hough segments grouped into one left and one right line; the Hough detector's
stateless half, and the segment finder `lanetrack setup` uses (one copy for both).

The frame's brightness is its brightest channel (yellow paint is as bright there as white).
The region of interest is a trapezoid from the frame's own size (`[hough]` roi_*), and segment
sizes are relative to the frame height. A left line rises to the right in the image: segments
split into sides by the sign of their slope, and each side's segments are averaged (weighted by
length, after dropping those far from the side's line of the frame before, or from the side's
median) into one line x = b y + c in input pixels.
"""

from __future__ import annotations

from functools import lru_cache

import cv2
import numpy as np

from lanetrack.config import HoughConfig
from lanetrack.frame import Side

SIDES: tuple[Side, Side] = ("left", "right")


MIN_GROUP_SHARE = 0.1  # of a side's segment length: a group of segments this strong is a line


def brightness(frame: np.ndarray) -> np.ndarray:
    """The brightest of a BGR frame's channels, per pixel."""
    return cv2.max(cv2.max(frame[..., 0], frame[..., 1]), frame[..., 2])


def edges(gray: np.ndarray, config: HoughConfig) -> np.ndarray:
    """Canny edges of a one-channel image, after a 5x5 blur (so asphalt grain gives none)."""
    return cv2.Canny(cv2.GaussianBlur(gray, (5, 5), 0), *config.canny)


@lru_cache(maxsize=4)
def roi_stencil(size: tuple[int, int], config: HoughConfig) -> np.ndarray:
    """The region of interest (255 inside) for frames of `size` (w, h): a trapezoid from the
    bottom row up to config.roi_top, centred, its edges config.roi_bottom_width and roi_top_width wide."""
    w, h = size
    top = config.roi_top * h
    half_top, half_bottom = config.roi_top_width * w / 2, config.roi_bottom_width * w / 2
    corners = np.array([[w / 2 - half_bottom, h], [w / 2 - half_top, top], [w / 2 + half_top, top],
                        [w / 2 + half_bottom, h]])
    stencil = np.zeros((h, w), np.uint8)
    cv2.fillPoly(stencil, [np.round(corners).astype(np.int32)], 255)
    stencil.flags.writeable = False
    return stencil


def edge_mask(frame: np.ndarray, config: HoughConfig) -> np.ndarray:
    """The edges of one input frame inside the region of interest (input size)."""
    h, w = frame.shape[:2]
    return cv2.bitwise_and(edges(brightness(frame), config), roi_stencil((w, h), config))


def line_segments(edge_image: np.ndarray, config: HoughConfig, height: int) -> np.ndarray:
    """HoughLinesP segments (N, 4: x1, y1, x2, y2) of an edge image, slanted between
    config.min_angle_deg and max_angle_deg from horizontal; sizes are shares of `height`, the frame's
    (the edge image may be a band of it)."""
    found = cv2.HoughLinesP(edge_image, 1, np.pi / 180, max(10, round(config.votes * height)),
                            minLineLength=max(8, round(config.min_length * height)),
                            maxLineGap=max(2, round(config.max_gap * height)))
    if found is None:
        return np.empty((0, 4))
    segments = found.reshape(-1, 4).astype(np.float64)
    dx, dy = segments[:, 2] - segments[:, 0], segments[:, 3] - segments[:, 1]
    slant = np.degrees(np.arctan2(np.abs(dy), np.abs(dx)))
    return segments[(slant >= config.min_angle_deg) & (slant <= config.max_angle_deg)]


def side_lines(segments: np.ndarray, size: tuple[int, int], config: HoughConfig,
               near: dict[Side, np.ndarray | None] | None = None) -> dict[Side, np.ndarray | None]:
    """One line (b, c) of x = b y + c per side, in the segments' pixels, for frames of `size`.

    Left segments fall to the left going down (dx/dy < 0) and lie in the left half, right ones
    the mirror. Each side's line is the length-weighted mean of its segments whose lines cross
    the bottom row within config.spread (share of the width) of a reference there, so a stray (a
    car's edge, the road's edge, an adjacent lane's line) does not pull it: the side's line in
    `near` (last frame's) when given, otherwise the innermost strong group of segments. Without
    `near`, kept segments shorter in all than two shortest segments (the two edges of a paint
    stripe) are no line: one stray edge would otherwise start a line that `near` then holds on to."""
    out: dict[Side, np.ndarray | None] = dict.fromkeys(SIDES)
    if not len(segments):
        return out
    w, h = size
    dx, dy = segments[:, 2] - segments[:, 0], segments[:, 3] - segments[:, 1]
    slope = dx / dy  # segments are never horizontal here: line_segments keeps slanted ones
    intercept = segments[:, 0] - slope * segments[:, 1]
    at_bottom = slope * h + intercept
    length = np.hypot(dx, dy)
    middle_x = (segments[:, 0] + segments[:, 2]) / 2
    sides: tuple[tuple[Side, np.ndarray], ...] = (("left", (slope < 0) & (middle_x < w / 2)),
                                                  ("right", (slope > 0) & (middle_x >= w / 2)))
    for side, on_side in sides:
        if not on_side.any():
            continue
        xs, weights = at_bottom[on_side], length[on_side]
        previous = None if near is None else near[side]
        if previous is not None:
            reference = previous[0] * h + previous[1]
        else:
            reference = _innermost(xs, weights, config.spread * w, inner_is_right=side == "left")
        keep = np.abs(xs - reference) < config.spread * w
        if keep.any() and (previous is not None or weights[keep].sum() >= 2 * config.min_length * h):
            kept = weights[keep]
            out[side] = np.array([np.average(slope[on_side][keep], weights=kept),
                                  np.average(intercept[on_side][keep], weights=kept)])
    return out


def frame_lines(frame: np.ndarray, config: HoughConfig) -> dict[Side, np.ndarray | None]:
    """One frame's line a side (x = b y + c in its pixels) as the detector measures it before any
    smoothing: what `lanetrack setup` falls back on."""
    h, w = frame.shape[:2]
    return side_lines(line_segments(edge_mask(frame, config), config, h), (w, h), config)


def _innermost(xs: np.ndarray, weights: np.ndarray, gap: float, inner_is_right: bool) -> float:
    """Where the innermost group (nearest the car) of one side's bottom crossings `xs` is: the
    crossings split into groups at gaps wider than `gap`, of the groups with MIN_GROUP_SHARE of
    the side's length the one nearest the middle. The ego lane's line is the first line beside
    the car, a dashed one often shorter in view than the solid road edge beyond it."""
    order = np.argsort(xs)
    xs, weights = xs[order], weights[order]
    groups = np.split(np.arange(len(xs)), np.flatnonzero(np.diff(xs) > gap) + 1)
    strong = [g for g in groups if weights[g].sum() >= MIN_GROUP_SHARE * weights.sum()]
    group = strong[-1] if inner_is_right else strong[0]
    return float(np.average(xs[group], weights=weights[group]))
