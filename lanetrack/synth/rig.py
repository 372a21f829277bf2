"""The synthetic cameras: a lens and its mount on the road (`Rig`), derived from a perspective
preset or given outright (`SyntheticCamera`, CAMERAS).

A mount's rotation holds the road axes (X right, Y forward, Z up) in camera coordinates.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from lanetrack.config import LanetrackConfig, PerspectiveConfig
from lanetrack.geometry.birdseye import TELEMETRY_ROW_STEP, build_birdseye, quad_rows, road_pose
from lanetrack.geometry.camera import CameraModel, camera_for
from lanetrack.synth.scenarios import Scene

TRUTH_TOP_M = 20.0  # a synthetic camera's truth rows start where the road is this far ahead


@dataclass(frozen=True)
class CameraMount:
    """Road axes (columns X right, Y forward, Z up) in camera coordinates and the camera height."""

    rotation: np.ndarray
    height_m: float
    pitch_deg: float
    yaw_deg: float


def _yawed(right0: np.ndarray, forward0: np.ndarray, up: np.ndarray, yaw_deg: float) -> np.ndarray:
    """Road axes of a camera turned `yaw_deg` to the right about the road's up axis."""
    yaw = math.radians(yaw_deg)
    forward = math.cos(yaw) * forward0 - math.sin(yaw) * right0
    right = math.cos(yaw) * right0 + math.sin(yaw) * forward0
    return np.column_stack([right, forward, up])


def camera_mount(camera: CameraModel, perspective: PerspectiveConfig, *,
                 yaw_deg: float | None = None) -> CameraMount:
    """The mount that makes the perspective preset valid for this camera.

    Height, pitch and the road plane come from `birdseye.road_pose`. The yaw is where the preset's
    canvas columns (the lane direction) point on the road: for the Udacity preset the lane's
    vanishing point is ~35 px left of the principal point, i.e. the camera looks 1.7 deg right of
    the lane. With zero yaw a straight lane would slant ~180 canvas px across the bird's-eye view.
    """
    birdseye = build_birdseye(camera, perspective)
    pose = road_pose(camera, birdseye.canvas_from_undistorted, birdseye.xm_per_px, birdseye.ym_per_px)
    right0, forward0, up = pose.rotation.T
    if yaw_deg is None:
        lane = camera.inverse_matrix @ birdseye.undistorted_from_canvas[:, 1]
        lane = -lane if lane @ forward0 < 0 else lane
        yaw_deg = math.degrees(math.atan2(-(lane @ right0), lane @ forward0))
    return CameraMount(_yawed(right0, forward0, up, yaw_deg), pose.height_m, pose.pitch_deg, yaw_deg)


@dataclass(frozen=True)
class Rig:
    """What a clip is filmed with: the lens at the clip's size, its mount, the input rows the
    ground truth lists, and the first row of the car's hood in each column (None: no hood)."""

    camera: CameraModel
    mount: CameraMount
    rows: np.ndarray
    hood_top: np.ndarray | None = None


def preset_rig(scene: Scene, config: LanetrackConfig) -> Rig:
    """The config's camera at the mount its perspective preset implies; truth rows from the quad top."""
    camera = camera_for(config, scene.size)
    mount = camera_mount(camera, config.perspective, yaw_deg=scene.camera_yaw_deg)
    if scene.camera_pitch_offset_deg:
        mount = _pitched(mount, scene.camera_pitch_offset_deg)
    return Rig(camera, mount, quad_rows(config.perspective, scene.size[1]))


def _pitched(mount: CameraMount, offset_deg: float) -> CameraMount:
    """The mount with the camera turned `offset_deg` further down about its own x axis (camera y
    points down, so the road's forward axis rises in the image)."""
    angle = math.radians(offset_deg)
    c, s = math.cos(angle), math.sin(angle)
    turn = np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])
    return replace(mount, rotation=turn @ mount.rotation, pitch_deg=mount.pitch_deg + offset_deg)


@dataclass(frozen=True)
class SyntheticCamera:
    """A camera of the project's own design, lens and mount given outright (not derived from a
    preset), so a clip tests the whole new-camera path (`lanetrack setup`, then `process`) against
    exact ground truth. Pitch is positive looking down, yaw positive looking right of the lane,
    roll positive turned clockwise about the optical axis (the horizon falls to the right)."""

    description: str
    size: tuple[int, int]
    focal_px: float
    principal_point: tuple[float, float]
    dist: tuple[float, float, float, float, float]
    height_m: float
    pitch_deg: float
    yaw_deg: float
    hood_fraction: float  # of the image height the hood covers in the middle column (0: none)
    hood_sag: float  # how much lower (fraction of the height) the hood's edge is at the sides
    roll_deg: float = 0.0

    def model(self, size: tuple[int, int] | None = None) -> CameraModel:
        """The lens at its own size, or scaled to `size` (same aspect ratio)."""
        (cx, cy), f = self.principal_point, self.focal_px
        matrix = np.array([[f, 0, cx], [0, f, cy], [0, 0, 1]], np.float64)
        camera = CameraModel(matrix, np.array(self.dist, np.float64), self.size, 0.0)
        return camera if size is None else camera.scaled_to(size)

    def mount(self) -> CameraMount:
        pitch = math.radians(self.pitch_deg)
        forward0 = np.array([0.0, -math.sin(pitch), math.cos(pitch)])  # camera y points down
        up = np.array([0.0, -math.cos(pitch), -math.sin(pitch)])
        roll = math.radians(self.roll_deg)
        turned = np.array([[math.cos(roll), -math.sin(roll), 0.0], [math.sin(roll), math.cos(roll), 0.0], [0, 0, 1]])
        return CameraMount(turned @ _yawed(np.array([1.0, 0.0, 0.0]), forward0, up, self.yaw_deg),
                           self.height_m, self.pitch_deg, self.yaw_deg)

    def rig(self, size: tuple[int, int]) -> Rig:
        """Truth rows from the first row of the TELEMETRY_ROW_STEP grid below the road point
        TRUTH_TOP_M ahead (the grid the TuSimple accuracy samples) down to the bottom."""
        camera, mount = self.model(size), self.mount()
        w, h = size
        ahead = mount.rotation @ np.array([0.0, TRUTH_TOP_M, -self.height_m])
        pinhole = ahead[:2] / ahead[2] * np.diag(camera.matrix)[:2] + camera.matrix[:2, 2]
        top = float(camera.distort_points(pinhole)[0, 1])
        rows = np.arange(math.ceil(top / TELEMETRY_ROW_STEP) * TELEMETRY_ROW_STEP, h)
        side = (np.arange(w) - w / 2) / (w / 2)
        # the hood turns with the camera: its edge tilts as the horizon does
        tilt = math.tan(math.radians(self.roll_deg)) * (np.arange(w) - w / 2)
        hood_top = np.round(h * (1 - self.hood_fraction + self.hood_sag * side ** 2) + tilt).astype(int)
        return Rig(camera, mount, rows, hood_top if self.hood_fraction else None)


CAMERAS: dict[str, SyntheticCamera] = {
    # Unlike the Udacity camera (58 deg across, 1.19 m up, 1.8 deg up, 1.7 deg right, no hood).
    "wide": SyntheticCamera(
        description="wide-angle dashcam, 80 deg across, 1.45 m up, looking 3.5 deg down and 2 deg"
                    " left, the hood in its bottom rows",
        size=(1280, 720), focal_px=760.0, principal_point=(652.0, 366.0),
        dist=(-0.16, 0.035, 0.0005, -0.0004, -0.003),
        height_m=1.45, pitch_deg=3.5, yaw_deg=-2.0, hood_fraction=0.07, hood_sag=0.03,
    ),
}
# The wide camera mounted askew: a known roll to measure setup's estimate against.
CAMERAS["wide_rolled"] = replace(
    CAMERAS["wide"], roll_deg=2.5,
    description="the wide camera turned 2.5 deg clockwise about its axis (the horizon falls to the right)")
PRESET_CAMERA = "preset"  # the config's camera, mounted as its perspective preset implies
