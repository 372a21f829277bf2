"""Road geometry of a camera from its own video: lane-marking segments, the lane's vanishing point
and horizon, pitch and yaw, the rows the car's hood covers, and a perspective quad on the ego lane.

Conventions:
- image points are pixels of the undistorted frame (the frame as decoded when the camera is not
  calibrated), x right, y down; a segment is (x1, y1, x2, y2);
- a line is a homogeneous 3-vector l with l·(x, y, 1) = 0, scaled so (l0, l1) is a unit normal:
  |l·p| is then the distance of p from the line in pixels;
- pitch is positive when the camera looks down at the road, yaw positive when it looks right of
  the lane direction (as in lanetrack.synth.rig);
- the vanishing point is the lane direction's: straight lane lines meet there, and so does every
  straight road-parallel line, so a flat road's horizon is the row through it (roll is taken as 0:
  one vanishing point does not determine it).

Everything here is a pure function of frames (numpy arrays) and numbers; `lanetrack setup` (the
command) reads the video and writes the preset.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from lanetrack.config import HoughConfig
from lanetrack.errors import LanetrackError
from lanetrack.frame import Side
from lanetrack.stages import hough_lines

# Segments: the Hough detector's edge and segment settings, slanted a little flatter (the next
# lanes' lines of a wide camera, or one that looks sideways, lie flat in the image)
BAND_TOP = 0.25  # of the height: rows above this are sky for any dashcam worth setting up
SEGMENTS = HoughConfig(min_angle_deg=12.0)

# Vanishing point
RANSAC_HYPOTHESES = 300
INLIER_ANGLE_DEG = 1.5  # a segment points at the vanishing point within this angle
MIN_SIDE_SHARE = 0.15  # of the inlier length each side (left-, right-leaning lines) must give
MIN_FRAME_INLIERS = 4
CURVE_FIT_DEPTH_RATIO = 2.0  # the farthest inlier segment at least this many times the nearest's distance
CONSISTENT_ROWS = 0.015  # of the height: a frame's horizon this close to the median agrees
CONSISTENT_COLUMNS = 0.04  # of the width (curves move the point sideways, not up or down)
MIN_CONSISTENT_SHARE = 0.4

# Hood: a static near-horizontal edge in the bottom rows, averaged over the frames
HOOD_BAND = 0.3  # of the height, at the bottom
HOOD_EDGE_SLOPE = 3.0  # |gy| must exceed this times |gx| (edges within ~18 deg of horizontal)
HOOD_EDGE_MIN = 40.0  # Sobel units (about 10 gray levels across the edge)
HOOD_EDGE_CONTRAST = 4.0  # times the column's median
HOOD_MIN_COLUMNS = 0.6  # share of the middle columns that must show the edge
HOOD_EDGE_PERCENTILE = 2.0  # the edge's highest rows, where it bulges up
HOOD_EDGE_SPAN = 0.05  # of the height: the hood's edge stays this close to its median row
HOOD_SOFT_SCALE = 4  # a soft edge is looked for again at 1/4 of the size

# Boundaries and quad
BOUNDARY_BINS = 400  # over [-0.5 w, 1.5 w]
BOUNDARY_SMOOTH = 0.01  # of the width: the histogram's smoothing (the paint's two edges merge)
BOUNDARY_WINDOW = 0.08  # of the width: a frame's intercepts this close to a peak are that boundary
MIN_PEAK_SHARE = 0.25  # of the highest peak on its side
QUAD_DEPTH_FRACTION = 0.1  # quad top at this fraction of the way from the horizon to its bottom
ROW_GRID = 10  # the quad top lands on this grid (the rows telemetry and TuSimple sample)
MIN_TOP_GAP = 0.03  # of the height: the quad top stays at least this far below the horizon

# Dash period
DASH_BAND_PX = 24  # canvas px each side of a boundary's column
DASH_MIN_LAG_PX, DASH_MIN_CORRELATION = 40, 0.3
MIN_DASH_FRAMES = 5


class RoadGeometryError(LanetrackError, ValueError):
    """The frames do not show a road this module can measure; the message says why."""


def lane_segments(brightness: np.ndarray, bottom_row: int) -> np.ndarray:
    """Straight edge segments (N, 4) between BAND_TOP and `bottom_row` slanted like lane lines:
    lanetrack.stages.hough_lines' Canny edges and probabilistic Hough segments (sizes relative to
    the frame height), with the SEGMENTS settings."""
    top = int(BAND_TOP * brightness.shape[0])
    band = hough_lines.edges(brightness[top:bottom_row], SEGMENTS)
    return hough_lines.line_segments(band, SEGMENTS, brightness.shape[0]) + [0, top, 0, top]


def segment_lines(segments: np.ndarray) -> np.ndarray:
    """Normalized homogeneous lines (N, 3) through the segments."""
    p = np.c_[segments[:, :2], np.ones(len(segments))]
    q = np.c_[segments[:, 2:], np.ones(len(segments))]
    lines = np.cross(p, q)
    return lines / np.linalg.norm(lines[:, :2], axis=1, keepdims=True)


def _lengths(segments: np.ndarray) -> np.ndarray:
    return np.hypot(segments[:, 2] - segments[:, 0], segments[:, 3] - segments[:, 1])


def _leans_left(segments: np.ndarray) -> np.ndarray:
    """True for segments whose top end is right of their bottom end (a lane line left of the
    vanishing point in the image)."""
    top_is_first = segments[:, 1] < segments[:, 3]
    top_x = np.where(top_is_first, segments[:, 0], segments[:, 2])
    bottom_x = np.where(top_is_first, segments[:, 2], segments[:, 0])
    return top_x > bottom_x


def pointing_at(segments: np.ndarray, point: np.ndarray, max_angle_deg: float) -> np.ndarray:
    """Which segments point at `point` (x, y) within the angle, from their midpoints; the point
    must lie above each segment (the road's vanishing point is above its lines)."""
    mid = (segments[:, :2] + segments[:, 2:]) / 2
    direction = segments[:, 2:] - segments[:, :2]
    to_point = point[None, :] - mid
    cross = np.abs(direction[:, 0] * to_point[:, 1] - direction[:, 1] * to_point[:, 0])
    sine = cross / np.maximum(np.linalg.norm(direction, axis=1) * np.linalg.norm(to_point, axis=1), 1e-9)
    return (sine < math.sin(math.radians(max_angle_deg))) & (to_point[:, 1] < 0)


def _refine(lines: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Weighted least-squares point closest (in pixels) to all the lines."""
    a = lines[:, :2] * weights[:, None]
    point, *_ = np.linalg.lstsq(a, -lines[:, 2] * weights, rcond=None)
    return point


def frame_vanishing_point(segments: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray] | None:
    """RANSAC over pairs of segments, one leaning each way; the score is the inlier length of the
    weaker side, so one line's two edges (which meet anywhere along it) cannot win. Returns the
    refined point and the inlier mask, or None when no point has MIN_FRAME_INLIERS."""
    if len(segments) < 2:
        return None
    left = _leans_left(segments)
    if left.all() or not left.any():
        return None
    lines, lengths = segment_lines(segments), _lengths(segments)
    left_index, right_index = np.flatnonzero(left), np.flatnonzero(~left)
    pick_l = rng.choice(left_index, RANSAC_HYPOTHESES, p=lengths[left_index] / lengths[left_index].sum())
    pick_r = rng.choice(right_index, RANSAC_HYPOTHESES, p=lengths[right_index] / lengths[right_index].sum())
    candidates = np.cross(lines[pick_l], lines[pick_r])
    ok = np.abs(candidates[:, 2]) > 1e-9
    if not ok.any():
        return None
    points = candidates[ok, :2] / candidates[ok, 2:3]
    best, best_score = None, 0.0
    for point in points:
        inliers = pointing_at(segments, point, INLIER_ANGLE_DEG)
        support_l, support_r = lengths[inliers & left].sum(), lengths[inliers & ~left].sum()
        score = min(support_l, support_r)
        if score > best_score and score >= MIN_SIDE_SHARE * (support_l + support_r):
            best, best_score = inliers, score
    if best is None or best.sum() < MIN_FRAME_INLIERS:
        return None
    point = _refine(lines[best], lengths[best])
    inliers = pointing_at(segments, point, INLIER_ANGLE_DEG)
    if inliers.sum() < MIN_FRAME_INLIERS or not (inliers & left).any() or not (inliers & ~left).any():
        return None
    point = _refine(lines[inliers], lengths[inliers])
    return _at_the_car(segments[inliers], lines[inliers], lengths[inliers], point), inliers


def _at_the_car(segments: np.ndarray, lines: np.ndarray, weights: np.ndarray, point: np.ndarray) -> np.ndarray:
    """The vanishing point of the lane's direction at the car, not ahead of it.

    On a curve of curvature k a lane line's direction at distance z ahead turns by k z, so a
    segment there points at a vanishing point shifted sideways by f k z, and z is proportional to
    1 / (row - horizon): fitting x = x0 + c / (row - y0) to the segments (linear in x0, c, y0)
    gives x0, the lane direction where the car is. Without segments over a range of distances
    the shift cannot be told from x0, and the plain point is kept.
    """
    mid_rows = (segments[:, 1] + segments[:, 3]) / 2
    u = 1 / np.maximum(mid_rows - point[1], 1.0)
    if u.max() < CURVE_FIT_DEPTH_RATIO * u.min():
        return point
    a = np.c_[lines[:, 0], lines[:, 0] * u, lines[:, 1]] * weights[:, None]
    (x0, _, y0), *_ = np.linalg.lstsq(a, -lines[:, 2] * weights, rcond=None)
    return np.array([x0, y0])


def lines_vanishing_point(lines: dict[Side, np.ndarray | None],
                          segments: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """The fallback for frames whose RANSAC points disagree: where the Hough detector's left and
    right line of the frame (x = b y + c, from lanetrack.stages.hough_lines.frame_lines: its region of
    interest in the lower middle of the frame, one averaged line a side) meet, with the segments
    that point there. Clutter beside and above the road (buildings, poles, trees) can outvote
    the lane lines in RANSAC over the whole band; it is outside the detector's region. None
    without both lines."""
    left, right = lines["left"], lines["right"]
    if left is None or right is None or left[0] == right[0]:
        return None
    y = (right[1] - left[1]) / (left[0] - right[0])
    point = np.array([left[0] * y + left[1], y])
    return point, pointing_at(segments, point, INLIER_ANGLE_DEG)


@dataclass(frozen=True)
class VanishingPoint:
    """The lane direction's vanishing point over many frames (the median of the frames' points)."""

    x: float
    y: float
    frames: int  # frames with a point of their own
    consistent: int  # of those, frames that agree with the median
    spread_px: tuple[float, float]  # median absolute deviation of the frames' x and y

    @property
    def point(self) -> np.ndarray:
        return np.array([self.x, self.y])


def combine_vanishing_points(points: list[np.ndarray], size: tuple[int, int]) -> VanishingPoint:
    """Median over the frames; frames within CONSISTENT_* of it count as agreeing. Raises
    RoadGeometryError when too few frames have a point or too few agree."""
    w, h = size
    if len(points) < 3:
        raise RoadGeometryError(
            f"no consistent vanishing point: lane lines converge in only {len(points)} of the sampled frames")
    xy = np.array(points)
    median = np.median(xy, axis=0)
    agree = (np.abs(xy[:, 0] - median[0]) < CONSISTENT_COLUMNS * w) & (np.abs(xy[:, 1] - median[1]) < CONSISTENT_ROWS * h)
    if agree.sum() < max(3, MIN_CONSISTENT_SHARE * len(points)):
        raise RoadGeometryError(
            f"no consistent vanishing point: the lines of only {int(agree.sum())} of {len(points)} frames"
            " meet near the same point")
    median = np.median(xy[agree], axis=0)
    spread = np.median(np.abs(xy[agree] - median), axis=0)
    return VanishingPoint(float(median[0]), float(median[1]), len(points), int(agree.sum()),
                          (float(spread[0]), float(spread[1])))


def hood_top_row(grays: list[np.ndarray]) -> int:
    """First row of the car's hood (the image height when none is in view).

    The hood's edge is the one near-horizontal edge in the bottom rows that stays in place while
    the road moves: averaged over the frames, horizontal gradients of the road (dash ends,
    shadows) blur away and the hood's stay. Only the middle third of the columns is searched:
    a hood spans it, while static shallow edges of a straight road (its shoulders) lie at the
    sides. The hood starts at the highest part of its edge there (hoods bulge up in the middle).
    An edge too soft to be found (a dashboard out of focus, lit only by the road at night) is
    looked for again at HOOD_SOFT_SCALE of the size, where it is that much sharper.
    """
    h = grays[0].shape[0]
    row = _hood_edge_row(grays)
    if row is None:
        small = [cv2.resize(gray, None, fx=1 / HOOD_SOFT_SCALE, fy=1 / HOOD_SOFT_SCALE, interpolation=cv2.INTER_AREA)
                 for gray in grays]
        found = _hood_edge_row(small)
        row = None if found is None else found * HOOD_SOFT_SCALE
    return h if row is None else row


def _hood_edge_row(grays: list[np.ndarray]) -> int | None:
    """`hood_top_row`'s edge at the frames' own size, or None when none is in view."""
    h, w = grays[0].shape
    top = int(h * (1 - HOOD_BAND))
    middle = slice(w // 3, 2 * w // 3)
    mean = np.zeros((h - top, middle.stop - middle.start), np.float32)
    for gray in grays:
        band = gray[top:, middle].astype(np.float32)
        gx = np.abs(cv2.Sobel(band, cv2.CV_32F, 1, 0, ksize=3))
        gy = np.abs(cv2.Sobel(band, cv2.CV_32F, 0, 1, ksize=3))
        mean += np.maximum(gy - HOOD_EDGE_SLOPE * gx, 0)
    mean /= len(grays)
    rows = np.argmax(mean, axis=0)
    peak = mean[rows, np.arange(mean.shape[1])]
    confident = (peak > HOOD_EDGE_MIN) & (peak > HOOD_EDGE_CONTRAST * np.median(mean, axis=0))
    edge = rows[confident]
    edge = edge[np.abs(edge - np.median(edge)) < HOOD_EDGE_SPAN * h] if len(edge) else edge
    if len(edge) < HOOD_MIN_COLUMNS * len(rows):
        return None
    return int(top + np.percentile(edge, HOOD_EDGE_PERCENTILE))


def intercepts(segments: np.ndarray, vanishing: np.ndarray, row: float) -> np.ndarray:
    """x at `row` of the lines from the vanishing point through each segment's midpoint."""
    mid = (segments[:, :2] + segments[:, 2:]) / 2
    return vanishing[0] + (mid[:, 0] - vanishing[0]) * (row - vanishing[1]) / (mid[:, 1] - vanishing[1])


@dataclass(frozen=True)
class Boundaries:
    """The ego lane's boundaries where they cross the quad's bottom row, and on how many frames
    each was seen."""

    left_x: float
    right_x: float
    row: float
    frames: tuple[int, int]


def ego_boundaries(x_at_row: np.ndarray, weights: np.ndarray, frame_index: np.ndarray, width: int,
                   center_x: float, row: float) -> Boundaries:
    """The ego lane's two boundaries on the bottom row, from the segments' intercepts there.

    First the nearest strong peak either side of `center_x` (the camera's column) in the
    length-weighted histogram over all frames finds each boundary roughly; then each frame's
    boundary is the weighted mean of its intercepts near that (both edges of the paint: its
    center), and the lane is the median over frames of their width and center, so a car that
    drifts in its lane does not blur the width.
    """
    edges = np.linspace(-0.5 * width, 1.5 * width, BOUNDARY_BINS + 1)
    histogram, _ = np.histogram(x_at_row, edges, weights=weights)
    bin_px = edges[1] - edges[0]
    histogram = cv2.GaussianBlur(histogram.astype(np.float64)[None, :], (0, 0), BOUNDARY_SMOOTH * width / bin_px)[0]
    centers = (edges[:-1] + edges[1:]) / 2
    peaks = np.flatnonzero((histogram[1:-1] > histogram[:-2]) & (histogram[1:-1] >= histogram[2:])) + 1
    per_frame = []
    for side, on_side in (("left", centers[peaks] < center_x), ("right", centers[peaks] > center_x)):
        candidates = peaks[on_side]
        if not len(candidates):
            raise RoadGeometryError(f"no {side} lane boundary found near the vehicle")
        strong = candidates[histogram[candidates] >= MIN_PEAK_SHARE * histogram[candidates].max()]
        rough = centers[strong[np.argmin(np.abs(centers[strong] - center_x))]]
        near = np.abs(x_at_row - rough) < BOUNDARY_WINDOW * width
        found = {}
        for frame in np.unique(frame_index[near]):
            mine = near & (frame_index == frame)
            found[int(frame)] = float(np.average(x_at_row[mine], weights=weights[mine]))
        per_frame.append(found)
    left, right = per_frame
    both = sorted(left.keys() & right.keys())
    if len(both) >= 3:
        lane_width = float(np.median([right[f] - left[f] for f in both]))
        center = float(np.median([(right[f] + left[f]) / 2 for f in both]))
        left_x, right_x = center - lane_width / 2, center + lane_width / 2
    else:
        left_x, right_x = float(np.median(list(left.values()))), float(np.median(list(right.values())))
    return Boundaries(left_x, right_x, row, (len(left), len(right)))


def quad_top_row(vanishing_y: float, bottom_row: float, height: int) -> int:
    """The quad's top: QUAD_DEPTH_FRACTION of the way down from the horizon (the road there is
    about 1 / QUAD_DEPTH_FRACTION times as far as at the bottom), on the ROW_GRID, and at least
    MIN_TOP_GAP below the horizon."""
    top = vanishing_y + QUAD_DEPTH_FRACTION * (bottom_row - vanishing_y)
    top = math.floor(top / ROW_GRID) * ROW_GRID
    lowest_allowed = vanishing_y + MIN_TOP_GAP * height
    while top < lowest_allowed:
        top += ROW_GRID
    if top >= bottom_row - ROW_GRID:
        raise RoadGeometryError(f"the horizon (row {vanishing_y:.0f}) is too close to the hood or the"
                                f" image bottom (row {bottom_row:.0f}) for a bird's-eye view")
    return int(top)


def lateral_direction_point(matrix: np.ndarray, vanishing: np.ndarray) -> np.ndarray:
    """Homogeneous image point (3,) where lines across the road meet (often at infinity).

    With roll taken as 0 the camera's x axis lies in the road plane, so the road's normal is
    perpendicular to it and to the lane direction d = K⁻¹ v; the across-road direction is d x n.
    A camera that looks straight down the lane gives (1, 0, 0): across-road lines are image rows.
    """
    lane = np.linalg.solve(matrix, np.array([vanishing[0], vanishing[1], 1.0]))
    lane /= np.linalg.norm(lane)
    normal = np.cross([1.0, 0.0, 0.0], lane)
    across = np.cross(lane, normal)
    point = matrix @ across
    return point / np.linalg.norm(point)


def source_quad(vanishing: np.ndarray, boundaries: Boundaries, top_row: float, across: np.ndarray) -> np.ndarray:
    """The src quad (top-left, bottom-left, bottom-right, top-right) on the two boundary lines
    through the vanishing point, its top and bottom edges across the road (through `across`,
    from lateral_direction_point): a true rectangle on a flat road, mapped to the dst rectangle.
    Its highest corner is on `top_row` and its lowest on the boundaries' row."""
    apex = np.array([vanishing[0], vanishing[1], 1.0])
    lines = [np.cross(apex, [x, boundaries.row, 1.0]) for x in (boundaries.left_x, boundaries.right_x)]

    def edge(row: float, lowest: bool) -> list[np.ndarray]:
        corners = []
        for index in (0, 1):
            start = np.cross(lines[index], [0.0, 1.0, -row])  # this boundary at `row`
            other = np.cross(np.cross(start, across), lines[1 - index])  # across the road to the other
            start, other = start[:2] / start[2], other[:2] / other[2]
            pair = (start, other) if index == 0 else (other, start)
            if (other[1] <= row) if lowest else (other[1] >= row):  # `row` is the extreme corner's
                return list(pair)
            corners = list(pair)
        return corners

    (top_left, top_right), (bottom_left, bottom_right) = edge(top_row, False), edge(boundaries.row, True)
    return np.array([top_left, bottom_left, bottom_right, top_right])


def pitch_yaw_deg(matrix: np.ndarray, vanishing: np.ndarray) -> tuple[float, float]:
    """Pitch and yaw of the camera relative to the lane direction, from its vanishing point."""
    ray = np.linalg.solve(matrix, np.array([vanishing[0], vanishing[1], 1.0]))
    pitch = math.degrees(math.atan2(-ray[1], math.hypot(ray[0], ray[2])))
    yaw = math.degrees(math.atan2(-ray[0], ray[2]))
    return pitch, yaw


def dash_period_px(canvases: list[np.ndarray], columns: tuple[float, float]) -> tuple[float, int] | None:
    """Period (canvas rows) of the dashes of a dashed boundary: the first autocorrelation peak of
    the brightness along each boundary's column band, the median over the canvases (bird's-eye
    frames, grayscale) that show one; with the number of those. None when fewer than
    MIN_DASH_FRAMES show a period (both lines solid, say)."""
    periods = []
    for canvas in canvases:
        h, w = canvas.shape
        for column in columns:
            lo, hi = max(0, int(column - DASH_BAND_PX)), min(w, int(column + DASH_BAND_PX))
            if hi - lo < DASH_BAND_PX:
                continue
            # the brightest column of the band follows the paint; its profile, minus its mean
            band = canvas[:, lo:hi].astype(np.float64)
            profile = band.max(axis=1) - np.median(band, axis=1)
            profile -= profile.mean()
            energy = float(profile @ profile)
            if energy <= 0:
                continue
            spectrum = np.fft.rfft(profile, 2 * h)
            correlation = np.fft.irfft(spectrum * np.conj(spectrum))[:h] / energy
            correlation /= (h - np.arange(h)) / h  # unbiased: fewer rows overlap at long lags
            lags = np.arange(DASH_MIN_LAG_PX, int(h * 0.6))
            if not len(lags):
                continue
            peaks = lags[1:-1][(correlation[lags[1:-1]] > correlation[lags[:-2]])
                               & (correlation[lags[1:-1]] >= correlation[lags[2:]])
                               & (correlation[lags[1:-1]] > DASH_MIN_CORRELATION)]
            dips = correlation[DASH_MIN_LAG_PX // 2: lags[0]]
            if len(peaks) and len(dips) and dips.min() < 0:  # a real alternation, not a slow trend
                periods.append(float(peaks[0]))
    if len(periods) < MIN_DASH_FRAMES:
        return None
    return float(np.median(periods)), len(periods)
