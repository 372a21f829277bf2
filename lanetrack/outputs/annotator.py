"""Drawing: the lane area reprojected onto the frame, a HUD, and a bird's-eye mini-map, put
together by `LaneAnnotator` (supervision style: `annotate(frame, result) -> image`).

The lane polygon is built in the bird's-eye canvas and its points are projected back (inverse
homography, then the lens model when drawing on the input frame); only the polygon's extent is
blended (band by band), so the cost does not grow with the frame size.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from functools import lru_cache
from typing import TYPE_CHECKING

import cv2
import numpy as np

from lanetrack.config import LanetrackConfig, OverlayConfig
from lanetrack.frame import LaneEstimate, SearchResult, Side, Window
from lanetrack.geometry.birdseye import Birdseye, boundary_curves, curves_in_canvas, hood_row

if TYPE_CHECKING:
    from lanetrack.frame import FrameResult

FONT = cv2.FONT_HERSHEY_SIMPLEX
HUD_SCALE = 0.8
HUD_LINE_PX = 34
HUD_MARGIN = 16
HUD_PANEL_WIDTH = 520
HUD_FULL_SIZE_WIDTH_PX = 1280  # frames at least this wide get the HUD at full size; narrower, in proportion
STRAIGHT_RADIUS_M = 5000  # the HUD (and the Rerun radius plot's range) calls anything above this straight
HUD_PANEL_DIM = 0.45  # the panel behind the HUD keeps this much of the frame's brightness
SUBPIXEL_BITS = 4  # antialiased outlines are filled at 1/16 px
SUBPIXEL_SCALE = 1 << SUBPIXEL_BITS
FILL_BANDS = 6  # bands blended separately, each over the lane's extent in it: the fastest count measured
MINIMAP_CURVE_SAMPLES = 16  # a 180-px-high mini-map needs no more points per curve
WHITE = (255, 255, 255)
LEFT_COLOR, RIGHT_COLOR = (255, 80, 0), (0, 80, 255)  # BGR: blue left, red right
WINDOW_COLOR, BAND_COLOR, FIT_COLOR = (0, 255, 0), (0, 120, 0), (0, 255, 255)
HISTORY_COLOR = (0, 110, 110)  # recent filtered fits, dim, under the current one
STATUS_COLORS = {"predicted": (0, 200, 255), "none": (0, 0, 255)}
WARNING_COLOR = (0, 0, 255)


@lru_cache(maxsize=4)
def _solid(shape: tuple[int, ...], dtype: str, color: tuple[int, int, int]) -> np.ndarray:
    """A read-only image of one color, made once per size (the mini-map copies it through masks)."""
    solid = np.empty(shape, np.dtype(dtype))
    solid[:] = color
    solid.flags.writeable = False
    return solid


@lru_cache(maxsize=4)
def _tint(color: tuple[int, int, int], alpha: float) -> np.ndarray:
    """The blend toward `color` as a per-pixel affine color map (3x4) for `cv2.transform`: the
    same result as `addWeighted` with a solid image, without reading one."""
    tint = np.hstack([np.eye(3) * (1 - alpha), np.multiply(color, alpha)[:, None]]).astype(np.float32)
    tint.flags.writeable = False
    return tint


def fill_lane(image: np.ndarray, polygon: np.ndarray, color: tuple[int, int, int], alpha: float) -> None:
    """Blend a filled polygon into `image` in place. The polygon's bounding box is cut into
    FILL_BANDS horizontal bands and each band is blended only over the polygon's extent in it:
    a lane seen in perspective is a trapezoid, about half of its bounding box."""
    height, width = image.shape[:2]
    x0, y0 = np.floor(polygon.min(axis=0)).astype(int)
    x1, y1 = np.ceil(polygon.max(axis=0)).astype(int)
    x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1 + 1, width), min(y1 + 1, height)
    if x1 <= x0 or y1 <= y0:
        return
    roi = image[y0:y1, x0:x1]
    stencil = np.zeros(roi.shape[:2], np.uint8)
    cv2.fillPoly(stencil, [np.round(polygon - (x0, y0)).astype(np.int32)], 255)
    tint = _tint(color, alpha)
    band_rows = -(-roi.shape[0] // FILL_BANDS)
    for top in range(0, roi.shape[0], band_rows):
        band = stencil[top : top + band_rows]
        x, y, w, h = cv2.boundingRect(band)
        if w:
            part = roi[top + y : top + y + h, x : x + w]
            cv2.copyTo(cv2.transform(part, tint), band[y : y + h, x : x + w], part)


def draw_lane(image: np.ndarray, left_pts: np.ndarray, right_pts: np.ndarray, config: OverlayConfig,
              solid: bool = True) -> None:
    """Lane area and boundaries (polylines in the image's own pixels) onto `image`, in place;
    an uncertain lane (`solid` false) is its boundaries only, so it does not look like a sure one."""
    if solid:
        fill_lane(image, np.vstack([left_pts, right_pts[::-1]]), config.lane_color, config.alpha)
    for points, color in ((left_pts, LEFT_COLOR), (right_pts, RIGHT_COLOR)):
        outline = np.round(stroke_outline(points, config.line_thickness) * SUBPIXEL_SCALE).astype(np.int32)
        cv2.fillPoly(image, [outline], color, cv2.LINE_AA, SUBPIXEL_BITS)


def above_row(points: np.ndarray, row: float) -> np.ndarray:
    """The part of a polyline (y increasing) above `row`, ended where it crosses the row."""
    below = np.flatnonzero(points[:, 1] > row)
    if not len(below) or below[0] == 0:
        return points[:0] if len(below) else points
    first = below[0]
    (x0, y0), (x1, y1) = points[first - 1], points[first]
    crossing = (x0 + (x1 - x0) * (row - y0) / (y1 - y0), row)
    return np.vstack([points[:first], crossing])


def stroke_outline(points: np.ndarray, thickness: float) -> np.ndarray:
    """The outline of a polyline drawn `thickness` wide (flat ends), as one polygon: filling it
    antialiased costs a quarter of a thick antialiased polylines call."""
    points = np.asarray(points, np.float64)
    tangent = np.empty_like(points)  # np.gradient along the polyline, without its generality
    tangent[1:-1] = (points[2:] - points[:-2]) / 2.0
    tangent[0], tangent[-1] = points[1] - points[0], points[-1] - points[-2]
    tangent /= np.maximum(np.sqrt((tangent * tangent).sum(axis=1, keepdims=True)), 1e-9)
    offset = tangent[:, ::-1] * (-thickness / 2, thickness / 2)  # the normal (-ty, tx), half thick
    return np.vstack([points + offset, (points - offset)[::-1]])


def describe_offset(offset_m: float) -> str:
    """'0.21 m left of center' style text; the vehicle is right of center when offset > 0."""
    if abs(offset_m) < 0.005:
        return "centered in lane"
    return f"{abs(offset_m):.2f} m {'right' if offset_m > 0 else 'left'} of center"


def describe_radius(radius_m: float, curvature_1pm: float) -> str:
    if radius_m >= STRAIGHT_RADIUS_M:
        return "straight"
    return f"{radius_m:,.0f} m {'right' if curvature_1pm > 0 else 'left'}"


def hud_lines(estimate: LaneEstimate, fps: float | None, dropped: int = 0) -> list[tuple[str, tuple[int, int, int]]]:
    m = estimate.measurement
    lines: list[tuple[str, tuple[int, int, int]]] = []
    if m is None:
        lines.append(("lane lost", STATUS_COLORS["none"]))
    else:
        lines.append((f"Radius: {describe_radius(m.radius_m, m.curvature_1pm)}", WHITE))
        lines.append((f"Vehicle: {describe_offset(m.offset_m)}", WHITE))
        status = f"Lane {m.lane_width_m:.2f} m  conf {estimate.confidence:.2f}  {estimate.source}"
        lines.append((status, STATUS_COLORS.get(estimate.source, WHITE)))
        if not estimate.confident:
            lines.append(("LANE UNCERTAIN: no warnings", WARNING_COLOR))
    if estimate.departure is not None:
        lines.append((f"LANE DEPARTURE {estimate.departure.upper()}", WARNING_COLOR))
    pace = [*([f"{fps:.0f} FPS"] if fps is not None else []), *([f"{dropped} dropped"] if dropped else [])]
    if pace:
        lines.append(("  ".join(pace), WHITE))
    return lines


class Hud:
    """Radius, offset, confidence/source, the FPS when asked for and the frames dropped at the top left, on a darkened panel so the
    text reads on any background (cheaper than outlining every glyph).

    The numbers are redrawn every `refresh_frames` frames, and at once when the status (lane
    lost, the source of the estimate, a departure warning) changes: values that change 25 times a second cannot be
    read, and rasterizing the text once per refresh costs a fifth of doing it every frame at 5.
    Between refreshes the same text layer is laid over each new frame's panel.
    """

    def __init__(self, refresh_frames: int) -> None:
        self.refresh_frames = refresh_frames
        self._text: np.ndarray | None = None
        self._status: tuple | None = None
        self._age = 0

    def reset(self) -> None:
        self._text, self._status, self._age = None, None, 0

    def draw(self, image: np.ndarray, estimate: LaneEstimate, fps: float | None, dropped: int = 0) -> None:
        """Onto `image`, in place (`dropped`: frames a live source dropped so far)."""
        status = (estimate.measurement is None, estimate.source, estimate.departure, estimate.confident, fps is None,
                  dropped > 0)
        if self._text is None or status != self._status or self._age >= self.refresh_frames:
            scale = min(1.0, image.shape[1] / HUD_FULL_SIZE_WIDTH_PX)
            self._text, self._status, self._age = render_hud_text(hud_lines(estimate, fps, dropped), scale), status, 0
        self._age += 1
        rows, cols = self._text.shape[:2]
        panel = image[HUD_MARGIN // 2 : HUD_MARGIN // 2 + rows, HUD_MARGIN // 2 : HUD_MARGIN // 2 + cols]
        cv2.convertScaleAbs(panel, panel, HUD_PANEL_DIM)
        cv2.max(panel, self._text[: panel.shape[0], : panel.shape[1]], panel)


def render_hud_text(lines: list[tuple[str, tuple[int, int, int]]], scale: float = 1.0) -> np.ndarray:
    """The HUD's lines drawn on black, the panel's size (laid over the darkened panel with max),
    `scale` times the full size (a narrow frame's HUD keeps its share of the width)."""
    line_px, margin = round(HUD_LINE_PX * scale), HUD_MARGIN // 2
    text = np.zeros((margin + line_px * len(lines), round(HUD_PANEL_WIDTH * scale) - margin, 3), np.uint8)
    for index, (line, color) in enumerate(lines):
        origin = (margin, margin + line_px * (index + 1) - round(8 * scale))
        cv2.putText(text, line, origin, FONT, HUD_SCALE * scale, color, 2 if scale > 0.6 else 1, cv2.LINE_AA)
    return text


def minimap(mask: np.ndarray, birdseye: Birdseye, search: SearchResult, estimate: LaneEstimate,
            width: int) -> np.ndarray:
    """The bird's-eye mask, `width` px wide, with the search (windows or band), its pixels, the
    measured fits (white), the recent filtered fits (dim) and the current filtered fits (yellow)."""
    scale = width / birdseye.canvas_size[0]
    height = round(birdseye.canvas_size[1] * scale)
    reduced = cv2.resize(mask, (width, height), interpolation=cv2.INTER_AREA)
    view = cv2.cvtColor(reduced // 3, cv2.COLOR_GRAY2BGR)
    bands, measured, history, filtered = _fit_curves(birdseye, (
        search.band_fits, [None if fit is None else fit.coeffs for fit in (search.left, search.right)],
        [*estimate.history[0], *estimate.history[1]], [estimate.left, estimate.right]))
    margin = (search.band_margin, 0)
    edges = [None if band is None else (band - margin, band + margin) for band in bands]
    marked = cv2.compare(reduced, 0, cv2.CMP_GT)  # type: ignore[call-overload]  # the stubs lack scalars
    sides: tuple[Side, Side] = ("left", "right")
    for side, pixels, band_edges, color in zip(sides, (search.left_pixels, search.right_pixels), edges,
                                               (LEFT_COLOR, RIGHT_COLOR), strict=True):
        if len(pixels):
            region = _search_region(marked.shape, search, side, band_edges, scale)
            cv2.copyTo(_solid(view.shape, view.dtype.str, color), cv2.bitwise_and(region, marked), view)
    for window in search.windows:
        cv2.rectangle(view, *_window_corners(window, scale), WINDOW_COLOR, 1)
    _draw_curves(view, [edge for band_edges in edges if band_edges is not None for edge in band_edges],
                 scale, BAND_COLOR, 1)
    for curves, color, thickness in ((measured, WHITE, 1), (history, HISTORY_COLOR, 1), (filtered, FIT_COLOR, 2)):
        _draw_curves(view, [curve for curve in curves if curve is not None], scale, color, thickness)
    return view


def _search_region(shape: tuple[int, int], search: SearchResult, side: Side,
                   band_edges: tuple[np.ndarray, np.ndarray] | None, scale: float) -> np.ndarray:
    """Where the search took one line's pixels (its windows, or its band between the two canvas
    curves `band_edges`), as a mini-map stencil: a line's pixels are the mask pixels inside it,
    so filling it over the mask colors them without scattering each pixel."""
    region = np.zeros(shape, np.uint8)
    if band_edges is not None:
        low, high = band_edges
        cv2.fillPoly(region, [np.round(np.vstack([low, high[::-1]]) * scale).astype(np.int32)], 255)
    for window in search.windows:
        if window.side == side:
            cv2.rectangle(region, *_window_corners(window, scale), 255, -1)
    return region


def _window_corners(window: Window, scale: float) -> tuple[tuple[int, int], tuple[int, int]]:
    return ((round(window.x_low * scale), round(window.y_low * scale)),
            (round(window.x_high * scale), round(window.y_high * scale)))


def _fit_curves(birdseye: Birdseye, groups: tuple[Sequence[np.ndarray | None], ...]) -> list[list[np.ndarray | None]]:
    """Canvas curves (N x 2) of each group's fits, None where a fit is None, all evaluated in one
    call."""
    fits = [fit for group in groups for fit in group]
    known = [fit for fit in fits if fit is not None]
    curves = iter(curves_in_canvas(birdseye, np.array(known), MINIMAP_CURVE_SAMPLES) if known else ())
    return [[None if fit is None else next(curves) for fit in group] for group in groups]


def _draw_curves(view: np.ndarray, curves: list[np.ndarray], scale: float, color: tuple[int, int, int],
                 thickness: int) -> None:
    """Canvas curves (each N x 2) scaled onto the mini-map, all in one polylines call."""
    if curves:
        cv2.polylines(view, list(np.round(np.asarray(curves) * scale).astype(np.int32)), False, color, thickness)


def place_minimap(image: np.ndarray, view: np.ndarray) -> None:
    """Paste the mini-map in the top-right corner (in place), if the frame is large enough."""
    height, width = view.shape[:2]
    if height + 2 * HUD_MARGIN > image.shape[0] or width + 2 * HUD_MARGIN > image.shape[1]:
        return
    x0 = image.shape[1] - width - HUD_MARGIN
    image[HUD_MARGIN : HUD_MARGIN + height, x0 : x0 + width] = view
    cv2.rectangle(image, (x0 - 1, HUD_MARGIN - 1), (x0 + width, HUD_MARGIN + height), WHITE, 1)


class LaneAnnotator:
    """Draws a frame's result onto its image, as `config.overlay` says: the lane area and
    boundaries, the HUD (a `Hud`, which keeps its text between refreshes) and the mini-map
    inset. Use one annotator per video, on its frames in order (`reset()` to start again).
    `canvas_mask` turns a result's mask into the bird's-eye canvas at the work scale for the
    mini-map: the pipeline detector's (`pipeline.detector.canvas_mask`); None when the mask is
    in that canvas already (the tracker's)."""

    def __init__(self, config: LanetrackConfig, birdseye: Birdseye, *,
                 canvas_mask: Callable[[np.ndarray], np.ndarray] | None = None) -> None:
        self.config, self.birdseye = config.overlay, birdseye
        self.hud = Hud(self.config.hud_refresh_frames)
        # drawing on the undistorted frame costs a full-frame remap; on the input frame, nothing
        undistorted = self.config.canvas == "undistorted"
        self._undistort_maps = birdseye.camera.undistort_maps() if undistorted else None
        self._canvas_mask = canvas_mask
        self._hood_row = hood_row(config.perspective, birdseye.camera.size)  # nothing is drawn below it

    def reset(self) -> None:
        self.hud.reset()

    def draw_minimap(self, result: FrameResult) -> np.ndarray:
        """The bird's-eye search view of `result`, `minimap_width` wide (the inset; the Rerun
        view shows it even when the overlay has it off)."""
        mask = result.mask if self._canvas_mask is None else self._canvas_mask(result.mask)
        return minimap(mask, self.birdseye, result.search, result.lane, self.config.minimap_width)

    def annotate(self, frame: np.ndarray, result: FrameResult, *, inset: np.ndarray | None = None,
                 pace: tuple[float | None, int] | None = None) -> np.ndarray:
        """A copy of `frame` (the input image of `result`) with the overlay drawn on it. Give
        the mini-map as `inset` when it is drawn already (`draw_minimap`), so it is not drawn
        twice, and the HUD's frames per second and frames dropped as `pace` when the result
        does not carry them yet (the run loop draws before it finishes the result)."""
        config, lane, curves = self.config, result.lane, result.boundaries
        fps, dropped = (result.fps, result.dropped) if pace is None else pace
        fps = fps if config.hud_fps else None  # the machine's figure: the same inputs give the same frames
        if self._undistort_maps is not None:
            image = cv2.remap(frame, *self._undistort_maps, cv2.INTER_LINEAR)
            if lane.left is not None and lane.right is not None:  # detected: `curves` are known
                curves = boundary_curves(self.birdseye, lane.left, lane.right, "undistorted")
        else:
            image = frame.copy()
        if curves is not None:
            if self._hood_row is not None:
                curves = above_row(curves[0], self._hood_row), above_row(curves[1], self._hood_row)
            if min(len(points) for points in curves) >= 2:
                draw_lane(image, *curves, config, lane.confident)
        if config.minimap and inset is None:
            inset = self.draw_minimap(result)
        if config.hud:
            self.hud.draw(image, lane, fps, dropped)
        if inset is not None and config.minimap:
            place_minimap(image, inset)
        return image
