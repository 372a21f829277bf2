"""Bird's-eye view of the road plane: the homography, one fused remap from the input frame, and
point transforms between the input image, the undistorted image and the bird's-eye canvas.

Coordinates used throughout lanetrack:
- input: pixels of the frame as decoded (lens-distorted);
- undistorted: pixels after removing lens distortion (the perspective `src` quad lives here);
- canvas: the bird's-eye image the perspective `dst` rectangle is given in (1280x720 by default);
  all fits x = f(y) (polynomials, see lanetrack.geometry.measure) are in canvas pixels;
- work: the canvas scaled by `work_scale`, the resolution the mask is computed at.

Undistortion and the perspective warp are fused into a single `cv2.remap` whose map goes from
work pixels straight to input pixels (`initUndistortRectifyMap` with a new camera matrix of
S·H·K), so a frame is resampled once, at the small size the search needs.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property, lru_cache

import cv2
import numpy as np

from lanetrack.config import ConfigError, PerspectiveConfig
from lanetrack.geometry.camera import CameraModel
from lanetrack.geometry.measure import polyval

CURVE_SAMPLES = 48
TELEMETRY_ROW_STEP = 10  # telemetry gives the boundaries every this many input rows (TuSimple samples them)
CURVE_TOP_MARGIN = 0.05  # of the canvas height, so curves reach the quad's top row
CURVE_BOTTOM_MARGIN = 0.08  # of the image height, below the undistorted image's bottom


@dataclass(frozen=True)
class RoadPose:
    """Pose of the road plane in camera coordinates (x right, y down, z forward), meters.

    `rotation` has the road axes as columns (X right, Y forward, Z up); `origin` is where the
    canvas's top-left corner lies on the road. `height_m` is the camera's height above the road,
    `pitch_deg` is positive when the camera looks down, `skew_deg` how far the quad is from a
    true rectangle on the road (0 for a consistent preset).
    """

    rotation: np.ndarray
    origin: np.ndarray
    height_m: float
    pitch_deg: float
    skew_deg: float


def homography(config: PerspectiveConfig, input_size: tuple[int, int]) -> np.ndarray:
    """Undistorted-image -> canvas homography; the src quad scales with the input size."""
    sx = input_size[0] / config.reference_size[0]
    sy = input_size[1] / config.reference_size[1]
    src = np.array(config.src, np.float32) * np.array([sx, sy], np.float32)
    return cv2.getPerspectiveTransform(src, np.array(config.dst, np.float32)).astype(np.float64)


def _plane_in_camera(camera: CameraModel, canvas_from_undistorted: np.ndarray) -> np.ndarray:
    """K⁻¹H⁻¹: canvas (x, y, 1) -> camera ray. Its columns are the road's canvas x and y axes and
    the canvas origin in camera coordinates, up to one common scale (plane-induced homography)."""
    return camera.inverse_matrix @ np.linalg.inv(canvas_from_undistorted)


def road_pose(camera: CameraModel, canvas_from_undistorted: np.ndarray, xm_per_px: float,
              ym_per_px: float) -> RoadPose:
    """Recover the road plane's pose from K and the homography (plane-induced homography)."""
    m = _plane_in_camera(camera, canvas_from_undistorted)
    scale = np.linalg.norm(m[:, 0]) / xm_per_px
    if m[2, 2] < 0:  # choose the sign that puts the road in front of the camera
        m = -m
    r1 = m[:, 0] / np.linalg.norm(m[:, 0])
    r2 = -m[:, 1] / np.linalg.norm(m[:, 1])
    skew = float(np.degrees(np.arcsin(np.clip(abs(r1 @ r2), 0, 1))))
    r3 = np.cross(r1, r2)
    r3 /= np.linalg.norm(r3)
    r2 = np.cross(r3, r1)
    origin = m[:, 2] / scale
    height = float(-(r3 @ origin))
    pitch = float(np.degrees(np.arcsin(np.clip(-r2[1], -1, 1))))
    return RoadPose(np.column_stack([r1, r2, r3]), origin, height, pitch, skew)


def derive_ym_per_px(camera: CameraModel, canvas_from_undistorted: np.ndarray, xm_per_px: float) -> float:
    """Forward meters per canvas pixel implied by the camera's intrinsics.

    The homography from the road plane to the image is K [r1 r2 t]; in canvas units its first
    two columns are mx·r1 and my·r2 with r1, r2 unit vectors, so my = mx·|K⁻¹H⁻¹ e2| / |K⁻¹H⁻¹ e1|.
    """
    m = _plane_in_camera(camera, canvas_from_undistorted)
    return float(xm_per_px * np.linalg.norm(m[:, 1]) / np.linalg.norm(m[:, 0]))


@dataclass(frozen=True)
class Birdseye:
    """The bird's-eye stage of one video: maps built once, transforms for points both ways."""

    camera: CameraModel
    canvas_from_undistorted: np.ndarray
    canvas_size: tuple[int, int]
    work_scale: float
    xm_per_px: float
    ym_per_px: float
    map1: np.ndarray
    map2: np.ndarray
    vehicle_point: tuple[float, float]
    curve_rows: tuple[float, float]

    @property
    def work_size(self) -> tuple[int, int]:
        return self.map1.shape[1], self.map1.shape[0]

    def warp(self, frame: np.ndarray) -> np.ndarray:
        """Input frame -> undistorted bird's-eye image at work resolution (one remap)."""
        return cv2.remap(frame, self.map1, self.map2, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)

    @cached_property
    def undistorted_from_canvas(self) -> np.ndarray:
        """The inverse homography, computed once (boundaries are projected with it every frame)."""
        return np.linalg.inv(self.canvas_from_undistorted)

    def canvas_to_undistorted(self, points: np.ndarray) -> np.ndarray:
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 1, 2)
        return cv2.perspectiveTransform(pts, self.undistorted_from_canvas).reshape(-1, 2)

    def canvas_to_input(self, points: np.ndarray) -> np.ndarray:
        return self.camera.distort_points(self.canvas_to_undistorted(points))

    def input_to_canvas(self, points: np.ndarray) -> np.ndarray:
        undistorted = self.camera.undistort_points(points).reshape(-1, 1, 2)
        return cv2.perspectiveTransform(undistorted, self.canvas_from_undistorted).reshape(-1, 2)


def build_birdseye(camera: CameraModel, config: PerspectiveConfig) -> Birdseye:
    """Build the fused input -> work bird's-eye map for a camera at its frame size."""
    canvas_from_undistorted = homography(config, camera.size)
    ym = config.ym_per_px
    if ym is None:
        if camera.is_ideal:
            raise ConfigError(
                "perspective.ym_per_px must be set for an uncalibrated camera (it cannot be derived)"
            )
        ym = derive_ym_per_px(camera, canvas_from_undistorted, config.xm_per_px)
    scale = config.work_scale
    work_size = (round(config.size[0] * scale), round(config.size[1] * scale))
    work_from_canvas = np.diag([work_size[0] / config.size[0], work_size[1] / config.size[1], 1.0])
    new_matrix = work_from_canvas @ canvas_from_undistorted @ camera.matrix
    map1, map2 = cv2.initUndistortRectifyMap(
        camera.matrix, camera.dist, np.eye(3), new_matrix, work_size, cv2.CV_16SC2
    )
    return Birdseye(
        camera, canvas_from_undistorted, config.size, work_size[0] / config.size[0],
        config.xm_per_px, ym, map1, map2, vehicle_point(camera, canvas_from_undistorted, config.xm_per_px, ym),
        curve_rows(camera, canvas_from_undistorted, config.size[1]),
    )


def hood_row(config: PerspectiveConfig, input_size: tuple[int, int]) -> float | None:
    """The configured hood row scaled to the input size (None: no hood in view)."""
    return None if config.hood_row is None else config.hood_row * input_size[1] / config.reference_size[1]


def curve_rows(camera: CameraModel, canvas_from_undistorted: np.ndarray, canvas_height: int) -> tuple[float, float]:
    """Canvas rows over which lane curves are drawn and projected: from a little above the
    canvas top to the canvas row that is CURVE_BOTTOM_MARGIN below the undistorted image's
    bottom, so the projected curve covers the input's bottom corners without approaching the
    row under the camera (which projects to infinity)."""
    h = camera.size[1]
    below = np.array([[[camera.matrix[0, 2], h * (1 + CURVE_BOTTOM_MARGIN)]]], np.float64)
    bottom = float(cv2.perspectiveTransform(below, canvas_from_undistorted)[0, 0, 1])
    return -CURVE_TOP_MARGIN * canvas_height, bottom


def vehicle_point(camera: CameraModel, canvas_from_undistorted: np.ndarray, xm_per_px: float,
                  ym_per_px: float) -> tuple[float, float]:
    """Canvas point of the vehicle (camera), where offset, width and curvature are measured.

    Calibrated: the road point under the camera (behind the canvas bottom), mapped through the
    plane-induced homography H K. Uncalibrated: the image's bottom row, in the column of the
    lane's vanishing point: the road line through the camera parallel to the lane meets the lane
    lines there and the camera's nadir far below the image, so near the car it is that column
    (to a fraction of a pixel for a camera within a few degrees of level), wherever the camera
    looks; the image center is that only for a camera that looks straight down the lane.
    """
    if camera.is_ideal:
        w, h = camera.size
        lane_direction = np.linalg.inv(canvas_from_undistorted)[:, 1]  # the canvas's y axis at infinity
        column = lane_direction[0] / lane_direction[2] if abs(lane_direction[2]) > 1e-12 else w / 2
        point = cv2.perspectiveTransform(np.array([[[column, h]]], np.float64), canvas_from_undistorted)
        return float(point[0, 0, 0]), float(point[0, 0, 1])
    pose = road_pose(camera, canvas_from_undistorted, xm_per_px, ym_per_px)
    foot = -pose.height_m * pose.rotation[:, 2]
    canvas = canvas_from_undistorted @ camera.matrix @ foot
    return float(canvas[0] / canvas[2]), float(canvas[1] / canvas[2])


def quad_rows(config: PerspectiveConfig, height: int, step: int = 1) -> np.ndarray:
    """Input rows from the perspective quad's top to the image bottom, every `step` rows: where
    telemetry (step 10) and ground truth (step 1) give the boundaries' x."""
    top = min(y for _, y in config.src) * height / config.reference_size[1]
    return np.arange(int(np.ceil(top)), height, step)


@lru_cache(maxsize=8)
def _curve_y(rows: tuple[float, float], samples: int) -> np.ndarray:
    """The sample rows of `curves_in_canvas`, made once (read-only; several fits a frame use them)."""
    y = np.linspace(*rows, samples)
    y.flags.writeable = False
    return y


def curves_in_canvas(birdseye: Birdseye, coeffs: np.ndarray, samples: int = CURVE_SAMPLES) -> np.ndarray:
    """Points (K, N, 2) of x = f(y) for K fits (K, terms) over the birdseye's curve rows, in
    canvas pixels: one array evaluation, so drawing a fit history costs one call, not K."""
    y = _curve_y(birdseye.curve_rows, samples)
    fits = np.atleast_2d(np.asarray(coeffs, np.float64))
    points = np.empty((len(fits), samples, 2))
    points[..., 0] = polyval(fits.T[..., None], y)
    points[..., 1] = y
    return points


def boundary_curves(birdseye: Birdseye, left: np.ndarray, right: np.ndarray,
                    canvas: str) -> tuple[np.ndarray, np.ndarray]:
    """Left and right boundary polylines in `canvas` ("input" or "undistorted") pixels, both
    projected in one call."""
    points = curves_in_canvas(birdseye, np.array([left, right]))
    project = birdseye.canvas_to_input if canvas == "input" else birdseye.canvas_to_undistorted
    left_pts, right_pts = project(points.reshape(-1, 2)).reshape(2, -1, 2)
    return left_pts, right_pts


def x_at_rows(polyline: np.ndarray, rows: np.ndarray) -> list[float | None]:
    """x of a polyline (y increasing) at the given rows; None outside its y range."""
    y, x = polyline[:, 1], polyline[:, 0]
    if len(y) < 2 or np.any(np.diff(y) <= 0):
        order = np.argsort(y)
        y, x = y[order], x[order]
    values = np.interp(rows, y, x).tolist()
    inside = ((rows >= y[0]) & (rows <= y[-1])).tolist()
    return [round(v, 2) if ok else None for v, ok in zip(values, inside)]
