"""Binary lane mask from color and gradient tests, computed on the bird's-eye image.

Lane paint is yellow (LAB b), bright (HLS lightness) or saturated (HLS saturation), and its
edges are strong, near-vertical gradients once the road is seen from above. The brightness,
saturation and gradient tests also fire on pale concrete, tar seams and shadow edges, so they
only count where the pixel is a ridge: lighter than the road beside it by `ridge_contrast`
(paint is a bright stripe narrower than `ridge_width`; a seam is dark, an edge is one-sided),
and not in the middle of a pale band wider than `max_line_width` (a strip of other surfacing).
Working on the bird's-eye image means lines are near vertical everywhere, so one direction
window fits the whole image. The ridge test runs on every pixel; the others, ANDed with it, only
at the few percent of pixels it passes. All tests run on uint8/int16/int32 arrays.
"""

from __future__ import annotations

import functools
import time
from typing import TYPE_CHECKING, NamedTuple

import cv2
import numpy as np

from lanetrack.config import ThresholdConfig

if TYPE_CHECKING:
    from lanetrack.geometry.birdseye import Birdseye

MASK_ON = 255
RIDGE_ALONE_SMOOTHING_PX = 24  # canvas rows: worn paint persists along the line, speckle does not
GAIN_STEPS = 16  # a dark frame's thresholds are scaled in steps of 1/16 of daylight's
FULL_LAB_FRACTION = 0.3  # above this share of candidates, converting the whole image is cheaper
# Generated exhaustively over all 2^24 colors with OpenCV's 8-bit BGR->LAB and BGR->HLS (the test
# tests/unit/stages/test_threshold.py::test_yellow_saturation_floor_is_exact regenerates and checks it): a
# color whose LAB b is at least 128 + i has an HLS saturation of at least
# YELLOW_SATURATION_FLOOR[i], so pixels below the floor cannot pass the yellow test and are never
# converted to LAB. The saturation plane is made for the other tests anyway.
YELLOW_SATURATION_FLOOR = (  # LAB b lower bound 128 + i -> least HLS S of any such color
    0, 1, 3, 5, 7, 9, 11, 12, 14, 16, 18, 20, 22, 24, 25, 27,
    29, 31, 33, 35, 37, 39, 41, 43, 45, 47, 49, 51, 53, 55, 57, 59,
    61, 63, 65, 67, 69, 71, 73, 75, 77, 79, 81, 84, 86, 88, 90, 92,
    95, 97, 99, 101, 103, 106, 108, 111, 113, 116, 118, 120, 123, 126, 129, 131,
    133, 137, 139, 142, 145, 147, 151, 153, 157, 159, 163, 167, 169, 173, 177, 180,
    183, 187, 191, 195, 200, 205, 209, 213, 217, 223, 229, 233, 239, 245, 251, 255,
    255, 255, 255, 255, 255, 255, 255, 255, 255, 255, 255, 255, 255, 255, 255, 255,
    255, 255, 255, 255, 255, 255, 255, 255, 255, 255, 255, 255, 255, 255, 255, 255,
)


def _in_range(channel: np.ndarray, bounds: tuple[int, int]) -> np.ndarray:
    return cv2.inRange(channel, int(bounds[0]), int(bounds[1]))


def yellow_floor(lab_b_low: int) -> int:
    """Least HLS saturation of any color whose LAB b is at least `lab_b_low` (0: no bound)."""
    return YELLOW_SATURATION_FLOOR[lab_b_low - 128] if lab_b_low >= 128 else 0


def yellow_pixels(bgr: np.ndarray, saturation: np.ndarray, config: ThresholdConfig) -> np.ndarray:
    """Flat indices (ascending) of yellow paint by LAB b; it stays yellow on pale concrete, where
    its lightness does not stand out. `saturation` is the image's HLS S plane.

    LAB is computed only for pixels saturated enough to be yellow enough (the exact floor of
    YELLOW_SATURATION_FLOOR), which on a road is a few percent of the image; the result is the
    same as converting every pixel.
    """
    floor = yellow_floor(config.lab_b[0])
    candidates = cv2.compare(saturation, floor, cv2.CMP_GE)  # type: ignore[call-overload]  # stubs lack scalars
    if floor == 0 or cv2.countNonZero(candidates) > FULL_LAB_FRACTION * candidates.size:
        return _nonzero(_in_range(cv2.cvtColor(bgr, cv2.COLOR_BGR2LAB)[..., 2], config.lab_b))
    flat = _nonzero(candidates)
    if not len(flat):
        return flat
    # one row of pixels: OpenCV converts a 1xN image 4x faster than an Nx1 one
    lab = cv2.cvtColor(bgr.reshape(-1, 3).take(flat, axis=0).reshape(1, -1, 3), cv2.COLOR_BGR2LAB)
    return np.compress(_in_range(lab[0, :, 2], config.lab_b).ravel() > 0, flat)


def build_lab_tables() -> None:
    """Have OpenCV build its BGR->LAB tables now: it builds them on a process's first LAB
    conversion, whatever its size, which takes 0.1-0.5 s here (the first frame's threshold)."""
    cv2.cvtColor(np.zeros((1, 1, 3), np.uint8), cv2.COLOR_BGR2LAB)


def yellow_mask(bgr: np.ndarray, config: ThresholdConfig) -> np.ndarray:
    """`yellow_pixels` as a 0/255 mask."""
    mask = np.zeros(bgr.shape[:2], np.uint8)
    saturation = cv2.extractChannel(cv2.cvtColor(bgr, cv2.COLOR_BGR2HLS), 2)
    mask.ravel()[yellow_pixels(bgr, saturation, config)] = MASK_ON
    return mask


def _nonzero(mask: np.ndarray) -> np.ndarray:
    """Flat indices (ascending) of a mask's nonzero pixels. Flat indices make the gathers that
    follow a `take` (5x faster than indexing with row and column arrays)."""
    points = cv2.findNonZero(mask)
    if points is None:
        return np.empty(0, np.intp)
    cols, rows = points.reshape(-1, 2).T
    return rows * mask.shape[1] + cols


def bright_test(lightness: np.ndarray, saturation: np.ndarray, config: ThresholdConfig) -> np.ndarray:
    """Bright (HLS L) or saturated-and-not-dark (HLS S), elementwise on arrays of any shape."""
    saturated = (saturation >= config.hls_s[0]) & (saturation <= config.hls_s[1]) & (lightness >= config.hls_s_min_lightness)
    return ((lightness >= config.hls_l[0]) & (lightness <= config.hls_l[1])) | saturated


def bright_mask(hls: np.ndarray, config: ThresholdConfig) -> np.ndarray:
    """`bright_test` over an HLS image, as a 0/255 mask."""
    return bright_test(hls[..., 1], hls[..., 2], config).astype(np.uint8) * MASK_ON


class RoadStrips(NamedTuple):
    """The mean lightness of the strip `ridge_width / 2` wide centred on each pixel, padded by
    `reach` columns on each side (the image's edge columns repeated): column x + reach is the
    strip centred on x, and columns x and x + 2 reach are the road strips that start
    `max_line_width` left and right of it (so a pixel anywhere inside a line compares with
    road, not paint)."""

    padded: np.ndarray
    reach: int  # px from a pixel to the middle of its road strips
    side: int  # px, a strip's width

    @classmethod
    def of(cls, lightness: np.ndarray, config: ThresholdConfig, scale: float) -> RoadStrips:
        side = max(1, round(config.ridge_width * scale / 2))
        reach = max(1, round(config.max_line_width * scale)) + side // 2
        strips = cv2.blur(lightness, (side, 1), borderType=cv2.BORDER_REPLICATE)
        return cls(cv2.copyMakeBorder(strips, 0, 0, reach, reach, cv2.BORDER_REPLICATE), reach, side)

    def road(self, width: int, padded: np.ndarray | None = None) -> np.ndarray:
        """The lighter of each pixel's two road strips (of `padded`, another image's strips)."""
        padded = self.padded if padded is None else padded
        return cv2.max(padded[:, :width], padded[:, 2 * self.reach :])


def ridge_pixels(lightness: np.ndarray, config: ThresholdConfig, scale: float,
                 strips: RoadStrips | None = None, gain: float = 1.0) -> np.ndarray:
    """Flat indices (ascending) of the pixels lighter by `ridge_contrast` than the road on BOTH
    sides (`RoadStrips`), except inside a pale band wider than paint. `strips` are the image's,
    if the caller has them.

    Taking the lighter side makes a one-sided step, such as a shadow edge or the border of a
    concrete patch, fail, while a painted stripe passes. So would the middle of a pale strip of
    surfacing (a seam's filler, a strip of older pavement) up to twice the sides' reach wide;
    its width gives it away. A pixel's band is its horizontal run of pixels lighter than the
    *darker* side by twice `ridge_contrast` (once would let pale concrete's own blotches join
    a line to its surroundings): that spans a whole pale strip, each of whose pixels has road
    on one side at least, but only a line. On a band at least `max_line_width` long a pixel
    counts only if it stands out of the `ridge_width / 2` beside it on both sides, by the share
    1 - max_line_width / ridge_width of its contrast (over the lighter road side) that a stripe
    as wide as `max_line_width` would keep: paint on a pale strip or in a sunlit gap between
    shadows does, the strip (even its edge beside a dark seam) does not.

    In a frame `gain` (`light_gain`) times as light as by day, a pale strip is as much fainter
    as the light, so the band's contrast scales by `gain`, and a pixel at least
    `low_light_paint_ratio` times as light as its lighter road side stays even on a band:
    headlit paint is blurred wide, but no surfacing is that much paler than the road.

    The band test runs on every other column of every fourth row (an eighth of the pixels; a
    run as long as a line is wide is still 7 or more samples, and a strip is long), and what it
    drops, it drops in blocks of 2 columns by 4 rows, and the blocks beside them.
    """
    strips = RoadStrips.of(lightness, config, scale) if strips is None else strips
    width, reach = lightness.shape[1], strips.reach
    ridge = cv2.compare(cv2.subtract(lightness, strips.road(width)), config.ridge_contrast, cv2.CMP_GE)  # type: ignore[call-overload]
    coarse = np.ascontiguousarray(strips.padded[::4, ::2])  # padded column 2 c is column c here
    lit = np.ascontiguousarray(lightness[::4, ::2])
    columns = lit.shape[1]
    left, right = coarse[:, :columns], coarse[:, reach : reach + columns]
    band_contrast = max(1, round(2 * config.ridge_contrast * gain))
    band = cv2.compare(cv2.subtract(lit, cv2.min(left, right)), band_contrast, cv2.CMP_GE)  # type: ignore[call-overload]
    # the long runs: a horizontal opening (erode's default border does not erode: a run cut by
    # the image's edge counts as long from half the width, as in `narrow_runs`)
    kernel = _row_kernel(max(3, round(config.max_line_width * scale / 2) | 1))
    long_runs = cv2.dilate(cv2.erode(band, kernel), kernel)
    if cv2.countNonZero(long_runs):
        # beside: the lighter of the centred strips just left and right of the pixel
        centre, step = reach // 2, max(1, strips.side // 4)
        beside = cv2.max(coarse[:, centre - step : centre - step + columns],
                         coarse[:, centre + step : centre + step + columns])
        share = 1 - config.max_line_width / config.ridge_width  # stands out: beside <= lit - share (lit - road)
        road = cv2.max(left, right)
        on_band = cv2.compare(beside, cv2.addWeighted(lit, 1 - share, road, share, 0), cv2.CMP_GT)  # type: ignore[call-overload]
        # a block decided from its first column: the next one's too (a band's edge column)
        on_band = cv2.bitwise_and(long_runs, on_band)
        if gain < 1 and config.low_light_paint_ratio is not None:
            paint = cv2.compare(lit, cv2.convertScaleAbs(road, alpha=config.low_light_paint_ratio), cv2.CMP_GE)
            on_band = cv2.bitwise_and(on_band, cv2.bitwise_not(paint))
        drop = cv2.dilate(on_band, _row_kernel(3))
        if cv2.countNonZero(drop):  # clear each sample's block of 4 rows by 2 columns
            keep = cv2.resize(cv2.compare(drop, 0, cv2.CMP_EQ), (width, lit.shape[0]),  # type: ignore[call-overload]
                              interpolation=cv2.INTER_NEAREST)
            for first in range(4):
                rows = ridge[first::4]
                cv2.bitwise_and(rows, keep[: len(rows)], dst=rows)
    return _nonzero(ridge)


@functools.lru_cache(maxsize=8)
def _row_kernel(length: int) -> np.ndarray:
    """A 1 x `length` morphology kernel (made once: allocating it costs as much as using it)."""
    return np.ones((1, length), np.uint8)


def ridge_mask(lightness: np.ndarray, config: ThresholdConfig, scale: float) -> np.ndarray:
    """`ridge_pixels` as a 0/255 mask."""
    mask = np.zeros(lightness.shape, np.uint8)
    mask.ravel()[ridge_pixels(lightness, config, scale)] = MASK_ON
    return mask


def _sobel(lightness: np.ndarray, config: ThresholdConfig) -> tuple[np.ndarray, np.ndarray, float]:
    """int16 Sobel x and y, plus the raw units of one threshold level (255 = strongest response,
    so thresholds do not depend on the kernel size)."""
    k = config.sobel_kernel
    kx, ky = cv2.getDerivKernels(1, 0, k)
    per_level = float(np.abs(kx).sum() / 2 * np.abs(ky).sum())
    return cv2.Sobel(lightness, cv2.CV_16S, 1, 0, ksize=k), cv2.Sobel(lightness, cv2.CV_16S, 0, 1, ksize=k), per_level


def edge_test(gx: np.ndarray, gy: np.ndarray, lightness: np.ndarray, config: ThresholdConfig,
              per_level: float) -> np.ndarray:
    """A strong (x or magnitude), near-vertical edge on lit road, elementwise on Sobel responses."""
    abs_x, abs_y = np.abs(gx.astype(np.int32)), np.abs(gy.astype(np.int32))
    sobel_x = (abs_x >= config.sobel_x[0] * per_level) & (abs_x <= config.sobel_x[1] * per_level)
    squared = abs_x * abs_x + abs_y * abs_y
    strong = (squared >= (config.magnitude[0] * per_level) ** 2) & (squared <= (config.magnitude[1] * per_level) ** 2)
    low, high = np.tan(config.direction[0]), np.tan(min(config.direction[1], np.pi / 2 - 1e-6))
    steep = (abs_y >= abs_x * low) & (abs_y <= abs_x * high)
    return (sobel_x | strong) & steep & (lightness >= config.gradient_min_lightness)


def gradient_mask(lightness: np.ndarray, config: ThresholdConfig) -> np.ndarray:
    """`edge_test` over a lightness image, as a 0/255 mask."""
    gx, gy, per_level = _sobel(lightness, config)
    return edge_test(gx, gy, lightness, config, per_level).astype(np.uint8) * MASK_ON


def lane_mask(bgr: np.ndarray, config: ThresholdConfig, *, scale: float = 1.0) -> np.ndarray:
    """The combined mask (uint8, 0 or 255): yellow OR (ridge AND (bright OR gradient OR ridge alone)).

    `scale` is the image's size relative to the bird's-eye canvas, in which `ridge_width` is
    given. The ridge test is dense and selective (a few percent of a road), so the other tests
    run only at its pixels. `bgr` is not modified.
    """
    if bgr.ndim != 3 or bgr.shape[2] != 3 or bgr.dtype != np.uint8:
        raise ValueError(f"expected a BGR uint8 image, got shape {bgr.shape} dtype {bgr.dtype}")
    hls = cv2.cvtColor(bgr, cv2.COLOR_BGR2HLS)
    lightness, saturation = cv2.extractChannel(hls, 1), cv2.extractChannel(hls, 2)
    gain = light_gain(lightness, config)
    config = dimmed(config, gain)
    mask = np.zeros(bgr.shape[:2], np.uint8)
    mask.ravel()[narrow_runs(yellow_pixels(bgr, saturation, config), bgr.shape[1], config, scale)] = MASK_ON
    strips = RoadStrips.of(lightness, config, scale)
    flat = ridge_pixels(lightness, config, scale, strips, gain)
    if not len(flat):
        return mask
    lit = lightness.ravel().take(flat)
    gx, gy, per_level = _sobel(lightness, config)
    keep = bright_test(lit, saturation.ravel().take(flat), config) | edge_test(
        gx.ravel().take(flat), gy.ravel().take(flat), lit, config, per_level)
    if config.ridge_alone_contrast is not None:
        along = max(1, round(RIDGE_ALONE_SMOOTHING_PX * scale))
        smoothed = cv2.blur(lightness, (1, along), borderType=cv2.BORDER_REPLICATE)
        # the smoothed image's road strips: box filters commute, so the strips smoothed
        road = strips.road(bgr.shape[1], cv2.blur(strips.padded, (1, along), borderType=cv2.BORDER_REPLICATE))
        keep |= smoothed.ravel().take(flat).astype(np.int16) - road.ravel().take(flat) >= config.ridge_alone_contrast
    mask.ravel()[np.compress(keep, flat)] = MASK_ON
    return mask


def light_gain(lightness: np.ndarray, config: ThresholdConfig) -> float:
    """How light the frame's road is against daylight: the median lightness of a sparse grid of
    pixels (1 in 64: a frame's light changes over whole regions) over `daylight_road_lightness`,
    at most 1 and in steps of 1 / GAIN_STEPS (so the dimmed configs are few and cached)."""
    level = float(np.median(lightness[::8, ::8]))
    return max(1, min(GAIN_STEPS, round(GAIN_STEPS * level / config.daylight_road_lightness))) / GAIN_STEPS


@functools.lru_cache(maxsize=2 * GAIN_STEPS)
def dimmed(config: ThresholdConfig, gain: float) -> ThresholdConfig:
    """`config` for a frame `gain` times as light as by day: its lightness levels and gradient
    thresholds scaled by `gain` (light reflected off the road scales with the light that falls
    on it). The ridge contrast stays: it is the sensor noise's and the texture's floor, and
    counting a ridge alone asks at least as much."""
    if gain >= 1:
        return config

    def level(value: int) -> int:
        return round(value * gain)

    alone = config.ridge_alone_contrast
    return config.model_copy(update={
        "hls_l": (level(config.hls_l[0]), config.hls_l[1]),
        "hls_s_min_lightness": level(config.hls_s_min_lightness),
        "gradient_min_lightness": level(config.gradient_min_lightness),
        "sobel_x": (level(config.sobel_x[0]), config.sobel_x[1]),
        "magnitude": (level(config.magnitude[0]), config.magnitude[1]),
        "ridge_alone_contrast": None if alone is None else max(config.ridge_contrast, level(alone)),
    })


def narrow_runs(flat: np.ndarray, image_width: int, config: ThresholdConfig, scale: float) -> np.ndarray:
    """The pixels (ascending flat indices) left after dropping every horizontal run of marked
    pixels at least `max_line_width` (canvas px) long: a yellow car or a sign is a blob, paint is
    a stripe. A run cut by the image's left or right edge counts as wide from half that width.
    This is a horizontal morphological opening's result, read from the run lengths of the few
    marked pixels instead of filtering the whole image."""
    if not len(flat):
        return flat
    width = max(3, round(config.max_line_width * scale) | 1)
    cols = flat % image_width
    starts = np.empty(len(flat), bool)
    starts[0] = True
    np.not_equal(np.diff(flat), 1, out=starts[1:])
    starts[1:] |= cols[1:] == 0  # a run does not continue onto the next row
    first = np.flatnonzero(starts)
    lengths = np.diff(first, append=len(flat))
    first_col = cols[first]
    cut = (first_col == 0) | (first_col + lengths == image_width)
    wide = lengths >= np.where(cut, width // 2 + 1, width)
    return flat[np.repeat(~wide, lengths)]


def prepare_mask(birdseye: Birdseye, config: ThresholdConfig, frame: np.ndarray) -> tuple[np.ndarray, dict[str, float]]:
    """Warp and threshold one input frame (the stateless half of a frame's work, so frames can be
    prepared ahead and elsewhere): the mask, and the ms of both stages ("warp", "threshold")."""
    started = time.perf_counter()
    warped = birdseye.warp(frame)
    warped_at = time.perf_counter()
    mask = lane_mask(warped, config, scale=birdseye.work_scale)
    return mask, {"warp": (warped_at - started) * 1e3, "threshold": (time.perf_counter() - warped_at) * 1e3}
