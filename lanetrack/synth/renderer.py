"""Synthetic dashcam road video with exact lane ground truth.

Real footage has no ground truth, so lanetrack renders its own: a calibrated pinhole camera with
lens distortion, mounted at the height, pitch and yaw that the perspective preset encodes (derived
from the preset's homography, not guessed), drives along a flat road whose centerline follows a
curvature profile of straights, clothoid transitions and arcs.

Rendering casts one ray per *input* (distorted) pixel onto the road plane once; per frame those
fixed road points are re-expressed in road-curvilinear coordinates (distance along the centerline
s, lateral offset d, both relative to the vehicle) by a few vectorized Newton steps, and the scene
is painted as a function of (s, d). Lines are box-filtered over each pixel's footprint, so a
painted line is symmetric about its true center. Ground truth projects the same lines forward
through the lens (`CameraModel.distort_points`), which the tests check against the pixels.

Conventions match the telemetry (see lanetrack.geometry.measure): d and the vehicle offset are positive to
the right of the lane center, curvature is positive when the road bends right.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterator
from dataclasses import dataclass, replace
from functools import cached_property
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from lanetrack.config import LanetrackConfig, PerspectiveConfig
from lanetrack.geometry.birdseye import TELEMETRY_ROW_STEP, build_birdseye, quad_rows, road_pose, x_at_rows
from lanetrack.geometry.camera import CameraModel, camera_for
from lanetrack.geometry.measure import radius_from_curvature
from lanetrack.io.video import VideoInfo, VideoSink
from lanetrack.outputs.telemetry import TelemetryWriter

# Road layout (meters). Line centers of the ego lane are at d = -+lane_width/2.
LINE_WIDTH_M = 0.15
DASH_M, GAP_M = 3.0, 9.0
SHOULDER_M = 0.8
JOINT_SPACING_M = 4.5  # transverse joints of concrete slabs
JOINT_WIDTH_M = 0.02

# Sampling of the world.
TABLE_STEP_M = 0.05  # centerline table resolution
BEHIND_M = 8.0  # centerline kept behind the vehicle (the bottom row sees ~4.5 m ahead)
MAX_RANGE_M = 250.0  # road drawn up to here, fading into haze
NEWTON_STEPS = 3
TRUTH_RANGE_M = (0.5, 150.0)  # centerline span projected for the ground truth
TRUTH_STEP_M = 0.05
TRUTH_TOP_M = 20.0  # a synthetic camera's truth rows start where the road is this far ahead
MIN_DEPTH_M = 0.3  # vehicle corners closer than this to the image plane are not drawn

# Curvature profile segments (meters).
LEAD_STRAIGHT_M = (30.0, 70.0)
TRANSITION_M = (30.0, 80.0)
SEGMENT_M = (60.0, 180.0)

# Appearance, linear 0..1 BGR.
ASPHALT_GRAY, CONCRETE_GRAY = 0.39, 0.66
JOINT_DARKENING = 0.35
SEAM_WIDTH_M, SEAM_DARKENING = 0.12, 0.45  # a tar-filled pavement seam
SEAM_STEP_GRAY = 0.08  # the pavement right of the seam is lighter (another surfacing)
SEAM_STRIP_GRAY = 0.14  # a strip of older, paler surfacing right of the seam (an edge on each side)
SEAM_WANDER_PERIOD_M = 160.0  # a seam laid by hand is not parallel to lines painted by machine
OVERPASS_SHADOW_M, OVERPASS_DEPTH = 14.0, 0.7
OVERPASS_SLANT = 0.6  # m along the road per m across: the shadow's edges cross the lines obliquely
GRAVEL_M = 1.0  # gravel strip beyond the paved shoulder
GRASS = np.float32([0.20, 0.36, 0.27])
GRAVEL = np.float32([0.45, 0.47, 0.48])
YELLOW = np.float32([0.18, 0.72, 0.90])
WHITE = np.float32([0.90, 0.90, 0.88])
HAZE = np.float32([0.80, 0.76, 0.72])
HOOD = np.float32([0.10, 0.10, 0.12])
HOOD_SHEEN = np.float32([0.22, 0.20, 0.18])  # the sky reflected near the hood's edge
HOOD_SHEEN_PX = 12.0  # at 720 rows
ZENITH = np.float32([0.78, 0.55, 0.35])
TREES = np.float32([0.16, 0.26, 0.18])
TEXTURE_TILE_PX, TEXTURE_RES_M = 512, 0.02
COARSE_TILE_PX, COARSE_RES_M = 256, 0.25
SHADOW_TILE_PX, SHADOW_RES_M = 1024, 0.08
SHADOW_DEPTH = 0.55  # fraction of light a shadow removes
VEHICLE_SHADOW_DEPTH = 0.6
TREE_ELEVATION_RAD = (0.01, 0.06)
VIGNETTE = 0.25  # brightness lost in the image corners
OPTICS_BLUR_SIGMA_PX = 0.6  # at 1280x720, scaled with the width
GLASS = np.array([0.55, 0.9])  # window band, fractions of the body height
NEAR_PLANE_M = 1.0  # vehicle faces closer than this to the camera plane are not drawn
EDGE_SUBDIVISIONS = 6  # straight box edges bend through the lens
REFERENCE_WIDTH_PX = 1280
NOISE_BANK_HEIGHTS = 3  # noise buffer height in frames
NOISE_OFFSETS = 997  # distinct per-frame windows (prime: no short repeats)


class Scene(BaseModel):
    """Everything that defines one clip; a scene and its seed render the same video every time."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    duration_s: float = Field(10.0, gt=0, le=3600)
    fps: float = Field(25.0, gt=0, le=120)
    size: tuple[int, int] = (1280, 720)
    seed: int = Field(0, ge=0)
    speed_mps: float = Field(25.0, gt=0, le=60)
    radius_range_m: tuple[float, float] = Field((250.0, 3000.0), description="arcs' radius range")
    straight_probability: float = Field(0.3, ge=0, le=1, description="chance a segment is straight")
    curvature_scale: float = Field(1.0, ge=0, le=4, description="multiplies every curvature")
    lane_width_m: float = Field(3.7, ge=2.5, le=5.0)
    drift_m: float = Field(0.35, ge=0, le=0.5, description="amplitude of the lateral drift")
    asphalt_texture: float = Field(1.0, ge=0, le=2)
    concrete: float = Field(0.0, ge=0, le=1, description="fraction of the road on concrete patches")
    shadows: float = Field(0.0, ge=0, le=0.8, description="fraction of the road under tree shadows")
    paint_contrast: float = Field(1.0, ge=0.05, le=1, description="1 fresh paint, lower is faded")
    paint_wear: float = Field(0.0, ge=0, le=0.9, description="fraction of paint worn off in blotches")
    vehicles: int = Field(2, ge=0, le=20)
    brightness_variation: float = Field(0.1, ge=0, le=0.5, description="amplitude of exposure drift")
    noise_sigma: float = Field(2.0, ge=0, le=20, description="sensor noise std in 8-bit levels")
    crf: int = Field(20, ge=0, le=51)
    camera_yaw_deg: float | None = Field(
        None, description="camera yaw right of the lane direction; unset: derived from the preset"
    )
    transition_m: tuple[float, float] = Field(TRANSITION_M, description="clothoid transitions' length range")
    segment_m: tuple[float, float] = Field(SEGMENT_M, description="arcs' and straights' length range")
    lateral_moves: tuple[tuple[float, float, float], ...] = Field(
        (), description="(start s, duration s, shift m): smooth sideways moves of the vehicle, right"
        " positive, on top of the drift; a shift of one lane width is a lane change")
    seam_m: float | None = Field(
        None, description="lateral position d of a tar seam along the road, the pavement right of it lighter")
    seam_strip_m: float = Field(
        0.0, ge=0, le=1.5, description="width of a pale strip of surfacing right of the seam (0: none)")
    seam_wander_m: float = Field(
        0.0, ge=0, le=1.0, description="amplitude of the seam's sideways wander along the road")
    overpass_spacing_m: float | None = Field(
        None, gt=0, description="distance between the oblique shadow bands of overpasses (none if unset)")

    @model_validator(mode="after")
    def _check(self) -> Scene:
        low, high = self.radius_range_m
        if not 0 < low <= high:
            raise ValueError(f"radius_range_m: expected 0 < low <= high, got {list(self.radius_range_m)}")
        for name in ("transition_m", "segment_m"):
            low, high = getattr(self, name)
            if not 0 < low <= high:
                raise ValueError(f"{name}: expected 0 < low <= high, got {[low, high]}")
        if any(duration <= 0 for _, duration, _ in self.lateral_moves):
            raise ValueError("lateral_moves: every duration must be positive")
        if min(self.size) < 64:
            raise ValueError(f"size: at least 64x64, got {list(self.size)}")
        return self

    @property
    def frame_count(self) -> int:
        return max(1, round(self.duration_s * self.fps))


SCENARIOS: dict[str, Scene] = {
    "easy_straight": Scene(seed=1, straight_probability=1.0, vehicles=1, noise_sigma=1.5,
                           brightness_variation=0.05),
    "gentle_curves": Scene(seed=2, radius_range_m=(800, 3000), straight_probability=0.2, vehicles=3),
    "shadows_concrete": Scene(seed=3, radius_range_m=(600, 3000), concrete=0.6, shadows=0.35,
                              brightness_variation=0.2, vehicles=3),
    "worn_paint": Scene(seed=4, radius_range_m=(600, 3000), paint_contrast=0.35, paint_wear=0.4,
                        noise_sigma=3.0, vehicles=2),
    "tight_curves": Scene(seed=5, radius_range_m=(250, 600), straight_probability=0.1, speed_mps=17.0,
                          vehicles=2),
    "mixed": Scene(seed=6, radius_range_m=(400, 3000), straight_probability=0.2, concrete=0.3,
                   shadows=0.2, paint_wear=0.15, brightness_variation=0.15, vehicles=4),
    # Curvature changing fast: short clothoids between tight arcs, so a lagging filter shows.
    "sharp_transitions": Scene(seed=7, radius_range_m=(200, 500), straight_probability=0.15,
                               transition_m=(12.0, 25.0), segment_m=(25.0, 60.0), speed_mps=20.0,
                               vehicles=1),
    # Right into the next lane, then back: the ego lane (and lane_index) changes at each crossing.
    "lane_change": Scene(seed=8, duration_s=11.0, radius_range_m=(800, 3000), straight_probability=0.4,
                         drift_m=0.1, vehicles=0, lateral_moves=((1.0, 4.0, 3.7), (6.0, 4.0, -3.7))),
    # Drifting until a wheel is over a line, right then left, and back each time.
    "drift": Scene(seed=9, duration_s=12.0, radius_range_m=(1000, 3000), straight_probability=0.5,
                   drift_m=0.05, vehicles=1, lateral_moves=((1.0, 2.5, 1.2), (4.0, 2.5, -1.2),
                                                            (6.5, 2.5, -1.2), (9.5, 2.5, 1.2))),
    # A straight road with a tar seam in the lane beside lighter pavement, under overpass shadows;
    # a pale strip of surfacing right of the seam, wandering toward the dashed line and away,
    # looks like paint to the brightness and edge tests and is solid where the line is dashed.
    "seam_overpass": Scene(seed=10, straight_probability=1.0, seam_m=1.0, seam_strip_m=0.45,
                           seam_wander_m=0.2, overpass_spacing_m=90.0, vehicles=2),
}
SAMPLE_SCENARIO = "mixed"


def scenario(name: str, **overrides: Any) -> Scene:
    """A named scene (fixed seed) with some fields replaced, validated like the scene itself
    (pydantic's ValidationError names the bad field); KeyError lists the names."""
    if name not in SCENARIOS:
        raise KeyError(f"unknown scenario {name!r}; choose from {', '.join(SCENARIOS)}")
    base = SCENARIOS[name]
    return Scene.model_validate({**base.model_dump(), **overrides}) if overrides else base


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
    return Rig(camera, mount, quad_rows(config.perspective, scene.size[1]))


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


@dataclass(frozen=True)
class Road:
    """Centerline sampled every TABLE_STEP_M from s[0]: world x (east), y (north), heading, curvature.

    Heading is measured from +y toward +x, so a positive curvature (dheading/ds) bends right.
    """

    s0: float
    x: np.ndarray
    y: np.ndarray
    heading: np.ndarray
    curvature: np.ndarray

    @cached_property
    def grid(self) -> np.ndarray:
        """Arc length of each sample, built once (`at` runs several times a frame)."""
        return self.s0 + TABLE_STEP_M * np.arange(len(self.x))

    def at(self, s: float) -> tuple[float, float, float, float]:
        """(x, y, heading, curvature) at arc length s."""
        return tuple(float(np.interp(s, self.grid, a)) for a in (self.x, self.y, self.heading, self.curvature))


def curvature_knots(scene: Scene, length_m: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Piecewise-linear curvature: a lead straight, then arcs/straights joined by clothoids."""
    s = rng.uniform(*LEAD_STRAIGHT_M)
    knots_s, knots_k = [-BEHIND_M, s], [0.0, 0.0]
    log_r = np.log(scene.radius_range_m)
    while s < length_m:
        if rng.random() < scene.straight_probability:
            target = 0.0
        else:
            target = float(rng.choice((-1.0, 1.0)) / np.exp(rng.uniform(*log_r))) * scene.curvature_scale
        s += rng.uniform(*scene.transition_m)
        knots_s.append(s)
        knots_k.append(target)
        s += rng.uniform(*scene.segment_m)
        knots_s.append(s)
        knots_k.append(target)
    return np.array(knots_s), np.array(knots_k)


def build_road(knots_s: np.ndarray, knots_k: np.ndarray) -> Road:
    """Integrate the curvature profile into a centerline table (trapezoid rule)."""
    s = np.arange(knots_s[0], knots_s[-1], TABLE_STEP_M)
    curvature = np.interp(s, knots_s, knots_k)
    heading = np.concatenate([[0.0], np.cumsum((curvature[1:] + curvature[:-1]) / 2 * TABLE_STEP_M)])

    def integrate(v: np.ndarray) -> np.ndarray:
        return np.concatenate([[0.0], np.cumsum((v[1:] + v[:-1]) / 2 * TABLE_STEP_M)])

    return Road(float(s[0]), integrate(np.sin(heading)), integrate(np.cos(heading)), heading, curvature)


@dataclass(frozen=True)
class Vehicle:
    """A box in another lane: world arc position s0 at t=0, speed along s, lateral center d."""

    s0: float
    speed_mps: float
    d: float
    length_m: float
    width_m: float
    height_m: float
    color: tuple[float, float, float]


@dataclass(frozen=True)
class RenderedFrame:
    """One frame before encoding, with its ground-truth record (the telemetry format)."""

    image: np.ndarray
    truth: dict[str, Any]


def _value_noise(rng: np.random.Generator, shape: tuple[int, int], cells: list[int]) -> np.ndarray:
    """Tileable smooth noise in about -1..1: octaves of upsampled random grids (wrapped)."""
    out = np.zeros(shape, np.float32)
    for i, n in enumerate(cells):
        grid = rng.standard_normal((n, n)).astype(np.float32)
        wrapped = np.pad(grid, ((0, 1), (0, 1)), mode="wrap")
        up = cv2.resize(wrapped, (shape[1] + shape[1] // n, shape[0] + shape[0] // n),
                        interpolation=cv2.INTER_CUBIC)[: shape[0], : shape[1]]
        out += up / (2 ** i)
    return out / max(1e-6, float(np.abs(out).max()))


def _coverage(distance_inside: np.ndarray, footprint: np.ndarray) -> np.ndarray:
    """Box-filtered coverage of a region from the signed distance into it (m) and the footprint."""
    return np.clip(distance_inside / footprint + 0.5, 0.0, 1.0)


def _wrap(values: np.ndarray, period: float) -> np.ndarray:
    """values mod period (np.mod is ~5x slower on float32)."""
    return values - np.floor(values * np.float32(1 / period)) * np.float32(period)


def _footprints(values: np.ndarray) -> np.ndarray:
    """|d/dcol| + |d/drow| of a per-pixel quantity (m per pixel), edges replicated."""
    out = np.empty_like(values)
    out[:, :-1] = np.abs(values[:, 1:] - values[:, :-1])
    out[:, -1] = out[:, -2]
    rows = np.abs(values[1:] - values[:-1])
    out[:-1] += rows
    out[-1] += rows[-1]
    return out


class Renderer:
    """Renders the frames of one scene; `frame(i)` is deterministic for a scene and seed."""

    def __init__(self, scene: Scene, rig: Rig) -> None:
        self.scene = scene
        self.camera = rig.camera
        self.mount = rig.mount
        self.rows = rig.rows
        self._hood = self._hood_layer(rig.hood_top)
        rng = np.random.default_rng(scene.seed)
        length = scene.speed_mps * scene.duration_s * 1.1 + MAX_RANGE_M * 1.3 + 50
        self.road = build_road(*curvature_knots(scene, length, rng))
        self._drift = rng.uniform(0, 2 * np.pi, 2), rng.uniform((5.0, 11.0), (9.0, 17.0))
        self._textures(rng)
        self._surface(rng, length)
        self.vehicles = self._spawn_vehicles(rng)
        self._cast_rays()

    # ----- static precomputation -------------------------------------------------------------

    def _textures(self, rng: np.random.Generator) -> None:
        tile = (TEXTURE_TILE_PX, TEXTURE_TILE_PX)
        fine = _value_noise(rng, tile, [128, 256]) * 0.7 + rng.standard_normal(tile).astype(np.float32) * 0.3
        self._fine = cv2.GaussianBlur(fine, (0, 0), 0.8) * 0.09 * self.scene.asphalt_texture
        coarse_shape = (COARSE_TILE_PX, COARSE_TILE_PX)
        self._coarse = _value_noise(rng, coarse_shape, [8, 16, 32]) * 0.08 * self.scene.asphalt_texture
        self._wear = (_value_noise(rng, tile, [64, 128]) + 1) / 2
        wear_level = np.quantile(self._wear, self.scene.paint_wear) if self.scene.paint_wear else -1.0
        self._wear = np.clip((self._wear - wear_level) / 0.05, 0, 1).astype(np.float32)
        shadow = _value_noise(rng, (SHADOW_TILE_PX, SHADOW_TILE_PX), [16, 32, 128])
        if self.scene.shadows:
            level = np.quantile(shadow, 1 - self.scene.shadows)
            self._shadow = np.clip((shadow - level) / 0.03, 0, 1).astype(np.float32) * SHADOW_DEPTH
        else:
            self._shadow = None
        self._treeline = rng.uniform(*TREE_ELEVATION_RAD) * (1 + 0.5 * _value_noise(rng, (1, 720), [12, 48])[0])
        self._exposure_phase = rng.uniform(0, 2 * np.pi, 2)

    def _surface(self, rng: np.random.Generator, length: float) -> None:
        """Concrete patches as a per-s table of the patch's left edge d (inf: asphalt)."""
        n = int(length / TABLE_STEP_M) + 1
        edge = np.full(n, np.inf, np.float32)
        s, remaining = rng.uniform(20, 60), self.scene.concrete * length
        while remaining > 0 and s < length:
            patch = rng.uniform(40, 150)
            full = -self.scene.lane_width_m * 1.5 - SHOULDER_M
            # Full width, or the ego and right lanes with a seam just left of the yellow line.
            left = full if rng.random() < 0.6 else -self.scene.lane_width_m / 2 - rng.uniform(0.1, 0.4)
            edge[int(s / TABLE_STEP_M): int((s + patch) / TABLE_STEP_M)] = left
            remaining -= patch
            s += patch + rng.uniform(30, 120) * (1 - self.scene.concrete) / max(self.scene.concrete, 0.05)
        self._concrete_edge = edge

    def _spawn_vehicles(self, rng: np.random.Generator) -> list[Vehicle]:
        """Vehicles placed so each is 15-60 m ahead at some moment of the clip."""
        w, v = self.scene.lane_width_m, self.scene.speed_mps
        out = []
        for _ in range(self.scene.vehicles):
            oncoming = rng.random() < 0.4
            speed = -v * rng.uniform(0.7, 1.0) if oncoming else v * rng.uniform(0.85, 1.15)
            when = rng.uniform(0, self.scene.duration_s)
            s_when = self._vehicle_s(when) + rng.uniform(15, 60)
            truck = rng.random() < 0.25
            color = tuple(float(c) for c in rng.uniform(0.1, 0.85, 3))
            out.append(Vehicle(s_when - speed * when, speed, -w if oncoming else w,
                               rng.uniform(9, 14) if truck else rng.uniform(4.2, 4.9),
                               2.4 if truck else rng.uniform(1.7, 1.9),
                               3.2 if truck else rng.uniform(1.4, 1.6), color))
        return out

    def _cast_rays(self) -> None:
        """Per input pixel: the road point its ray hits, in the vehicle's road frame (fixed)."""
        w, h = self.scene.size
        ys, xs = np.mgrid[0:h, 0:w]
        pixels = np.c_[xs.ravel(), ys.ravel()].astype(np.float64)
        undistorted = self.camera.undistort_points(pixels, normalized=True)  # inverts distort_points
        rays = np.c_[undistorted, np.ones(len(undistorted))] @ self.mount.rotation  # road-frame dirs
        right, forward, up = (rays[:, i].reshape(h, w) for i in range(3))
        self._azimuth = np.arctan2(right, forward).astype(np.float32)
        self._elevation = np.arctan2(up, np.hypot(right, forward)).astype(np.float32)
        hits = up < -1e-9
        t = np.where(hits, self.mount.height_m / np.where(hits, -up, 1.0), np.inf)
        ground_x, ground_y = right * t, forward * t
        distance = np.hypot(ground_x, ground_y)
        visible = distance < MAX_RANGE_M
        band = np.flatnonzero(visible.any(axis=1))
        self._top = int(band[0]) if len(band) else h
        sl = slice(self._top, h)
        self._ground_x = np.where(visible, ground_x, 0.0)[sl].astype(np.float32)
        self._ground_y = np.where(visible, ground_y, MAX_RANGE_M)[sl].astype(np.float32)
        self._fog = (np.clip(np.where(visible, distance, MAX_RANGE_M) / MAX_RANGE_M, 0, 1)[sl] ** 2).astype(np.float32)
        self._road = visible[sl][..., None]
        tree_rows = np.flatnonzero(((self._elevation > -TREE_ELEVATION_RAD[0])
                                    & (self._elevation < 1.5 * TREE_ELEVATION_RAD[1])).any(axis=1))
        self._tree_rows = slice(int(tree_rows[0]), int(tree_rows[-1]) + 1) if len(tree_rows) else slice(0, 0)
        elevation = np.clip(self._elevation / 0.35, 0, 1)[..., None]
        self._sky = (HAZE * (1 - elevation) + ZENITH * elevation).astype(np.float32)
        r2 = ((xs - w / 2) / (w / 2)) ** 2 + ((ys - h / 2) / (h / 2)) ** 2
        self._vignette = np.repeat((1 - VIGNETTE * r2 / 2).astype(np.float32)[..., None], 3, axis=2)
        self._noise = self._noise_bank(np.random.default_rng(self.scene.seed))

    def _hood_layer(self, hood_top: np.ndarray | None) -> tuple[np.ndarray, np.ndarray] | None:
        """The hood's pixels (mask) and colors: fixed in every frame, like a real hood."""
        if hood_top is None:
            return None
        h = self.scene.size[1]
        below = np.arange(h)[:, None] - hood_top[None, :]
        mask = below >= 0
        sheen = np.exp(-np.maximum(below, 0) / (HOOD_SHEEN_PX * h / 720)).astype(np.float32)[..., None]
        color = HOOD + sheen * (HOOD_SHEEN - HOOD)
        return mask, cv2.convertScaleAbs(color, alpha=255.0)

    def _noise_bank(self, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray] | None:
        """Sensor noise: one tall Gaussian buffer, a different row window per frame (cheap)."""
        if not self.scene.noise_sigma:
            return None
        w, h = self.scene.size
        bank = np.empty((h * NOISE_BANK_HEIGHTS, w, 3), np.int16)
        cv2.setRNGSeed(self.scene.seed)
        cv2.randn(bank, 0, self.scene.noise_sigma)
        return bank, rng.integers(0, h * (NOISE_BANK_HEIGHTS - 1), NOISE_OFFSETS)

    # ----- per-frame state -------------------------------------------------------------------

    def _vehicle_s(self, time_s: float) -> float:
        return self.scene.speed_mps * time_s

    def _offset(self, time_s: float) -> float:
        phases, periods = self._drift
        wave = 0.6 * np.sin(2 * np.pi * time_s / periods[0] + phases[0]) \
            + 0.4 * np.sin(2 * np.pi * time_s / periods[1] + phases[1])
        moved = sum(shift * (1 - math.cos(math.pi * min(max((time_s - start) / duration, 0.0), 1.0))) / 2
                    for start, duration, shift in self.scene.lateral_moves)
        return float(self.scene.drift_m * wave) + moved

    def lane_index(self, offset: float) -> int:
        """Lane the vehicle's center is in, from its offset to the first lane's center (right +1)."""
        w = self.scene.lane_width_m
        return math.floor((offset + w / 2) / w)

    def _local_table(self, s_v: float, offset: float) -> tuple[np.ndarray, float]:
        """Centerline near the vehicle in its road frame: rows (X, Y, cos, sin of heading), s of row 0."""
        road = self.road
        first = max(0, int((s_v - BEHIND_M - road.s0) / TABLE_STEP_M))
        last = min(len(road.x), int((s_v + MAX_RANGE_M * 1.25 - road.s0) / TABLE_STEP_M) + 2)
        x0, y0, psi0, _ = road.at(s_v)
        ox, oy = x0 + offset * math.cos(psi0), y0 - offset * math.sin(psi0)
        dx, dy = road.x[first:last] - ox, road.y[first:last] - oy
        c, s = math.cos(psi0), math.sin(psi0)
        rel = road.heading[first:last] - psi0
        table = np.stack([dx * c - dy * s, dx * s + dy * c, np.cos(rel), np.sin(rel)], axis=1)
        return table.astype(np.float32), road.s0 + first * TABLE_STEP_M - s_v

    def _curvilinear(self, table: np.ndarray, s_first: float) -> tuple[np.ndarray, np.ndarray]:
        """(s relative to the vehicle, d) of every band pixel: Newton steps to the foot point."""
        px, py = self._ground_x, self._ground_y
        lut = table.reshape(1, -1, 4)
        zeros = np.zeros_like(px)
        index = (py - s_first) / TABLE_STEP_M
        limit = np.float32(table.shape[0] - 1.001)
        for step in range(NEWTON_STEPS + 1):
            np.clip(index, 0, limit, out=index)
            x, y, c, s = cv2.split(cv2.remap(lut, index, zeros, cv2.INTER_LINEAR,
                                             borderMode=cv2.BORDER_REPLICATE))
            ex, ey = px - x, py - y
            if step == NEWTON_STEPS:
                return index * TABLE_STEP_M + s_first, ex * c - ey * s
            index = index + (ex * s + ey * c) / TABLE_STEP_M

    def _vehicle_boxes(self, time_s: float, s_v: float, offset: float) -> list[tuple[float, list[np.ndarray], Vehicle, float]]:
        """Visible faces of each vehicle as camera-frame quads, farthest first."""
        road = self.road
        x0, y0, psi0, _ = road.at(s_v)
        ox, oy = x0 + offset * math.cos(psi0), y0 - offset * math.sin(psi0)
        c0, s0 = math.cos(psi0), math.sin(psi0)
        rot, height = self.mount.rotation, self.mount.height_m
        out = []
        for vehicle in self.vehicles:
            s_c = vehicle.s0 + vehicle.speed_mps * time_s
            if not s_v - BEHIND_M < s_c < s_v + MAX_RANGE_M * 0.6:
                continue
            xc, yc, psi, _ = road.at(s_c)
            xc, yc = xc + vehicle.d * math.cos(psi), yc - vehicle.d * math.sin(psi)
            tangent = np.array([math.sin(psi), math.cos(psi)])
            normal = np.array([math.cos(psi), -math.sin(psi)])
            corners = []
            for a, b, z in np.ndindex(2, 2, 2):
                p = np.array([xc, yc]) + (a - 0.5) * vehicle.length_m * tangent + (b - 0.5) * vehicle.width_m * normal
                dx, dy = p[0] - ox, p[1] - oy
                local = np.array([dx * c0 - dy * s0, dx * s0 + dy * c0, z * vehicle.height_m - height])
                corners.append(rot @ local)
            corners = np.array(corners).reshape(2, 2, 2, 3)
            if np.any(corners[..., 2] < MIN_DEPTH_M):
                continue
            center = corners.mean(axis=(0, 1, 2))
            faces = []
            for axis in range(3):
                for side in range(2):
                    quad = np.take(corners, side, axis=axis).reshape(4, 3)[[0, 1, 3, 2]]
                    outward = quad.mean(axis=0) - center
                    if outward @ quad.mean(axis=0) < 0:  # faces the camera
                        faces.append((axis, quad))
            out.append((float(np.linalg.norm(center)), faces, vehicle, s_c))
        return sorted(out, key=lambda item: -item[0])

    def _pinhole(self, points_cam: np.ndarray) -> np.ndarray:
        """Camera-frame points (N, 3) -> undistorted pixels (the ideal pinhole image)."""
        return points_cam[:, :2] / points_cam[:, 2:3] * np.diag(self.camera.matrix)[:2] + self.camera.matrix[:2, 2]

    def _project(self, points_cam: np.ndarray) -> np.ndarray:
        """Camera-frame points (N, 3) -> input pixels through the lens."""
        return self.camera.distort_points(self._pinhole(points_cam))

    def _draw_vehicles(self, image: np.ndarray, boxes: list) -> np.ndarray:
        """Paint the boxes far to near; returns the mask of pixels they cover."""
        mask = np.zeros(image.shape[:2], np.uint8)
        shift = 4
        for _, faces, vehicle, _ in boxes:
            for axis, quad in faces:
                edges = [quad[i] + (quad[(i + 1) % 4] - quad[i]) * f
                         for i in range(4) for f in np.linspace(0, 1, EDGE_SUBDIVISIONS, endpoint=False)]
                edges = np.array(edges)
                if edges[:, 2].min() < NEAR_PLANE_M:  # a face reaching beside/behind the camera
                    continue
                poly = np.round(self._project(edges) * (1 << shift)).astype(np.int32)
                shade = {0: 0.55, 1: 0.8, 2: 1.0}[axis]  # ends, sides, roof
                color = tuple(int(255 * c * shade) for c in vehicle.color)
                cv2.fillPoly(image, [poly], color, cv2.LINE_AA, shift)
                cv2.fillPoly(mask, [poly], 255, cv2.LINE_8, shift)
                if axis == 0:  # window band on the front/back face; quad: (b0 z0) (b0 z1) (b1 z1) (b1 z0)
                    left, right = quad[0] + (quad[1] - quad[0]) * GLASS[:, None], quad[3] + (quad[2] - quad[3]) * GLASS[:, None]
                    glass = np.array([left[0], right[0], right[1], left[1]])
                    glass_poly = np.round(self._project(glass) * (1 << shift)).astype(np.int32)
                    cv2.fillPoly(image, [glass_poly], (40, 35, 30), cv2.LINE_AA, shift)
        return mask

    # ----- painting ------------------------------------------------------------------------------

    def _paint_road(self, s_rel: np.ndarray, d: np.ndarray, s_v: float, boxes: list) -> np.ndarray:
        """Road colors of the band from (s, d); gray quantities stay single-channel for speed."""
        scene, w = self.scene, self.scene.lane_width_m
        s_abs = s_rel + np.float32(s_v)
        fp_d = np.maximum(_footprints(d), 1e-3)
        fp_s = np.maximum(_footprints(s_abs), 1e-3)
        # Texture fades out where a pixel covers many texels (it would only alias).
        detail = np.clip(1 - fp_s / 0.6, 0, 1)
        u, v = self._texel(self._fine, TEXTURE_RES_M, s_rel, d, s_v)
        fine = cv2.remap(self._fine, u, v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
        coarse = cv2.remap(self._coarse, *self._texel(self._coarse, COARSE_RES_M, s_rel, d, s_v),
                           cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
        index = np.clip((s_abs / TABLE_STEP_M).astype(np.int32), 0, len(self._concrete_edge) - 1)
        concrete = _coverage(d - self._concrete_edge[index], fp_d)
        joints = concrete * _coverage(
            JOINT_WIDTH_M / 2 - np.abs(_wrap(s_abs, JOINT_SPACING_M) - JOINT_SPACING_M / 2), fp_s)
        pavement = (ASPHALT_GRAY + concrete * (CONCRETE_GRAY - ASPHALT_GRAY)) * (1 - JOINT_DARKENING * joints)
        if scene.seam_m is not None:
            across = d - np.float32(scene.seam_m)  # from the seam
            if scene.seam_wander_m:
                across -= np.float32(scene.seam_wander_m) * np.sin(s_abs * np.float32(2 * np.pi / SEAM_WANDER_PERIOD_M))
            strip = scene.seam_strip_m / 2 + SEAM_WIDTH_M / 4  # from the seam's middle to the strip's
            pavement = (pavement + SEAM_STEP_GRAY * _coverage(across, fp_d)
                        + SEAM_STRIP_GRAY * _coverage(scene.seam_strip_m / 2 - np.abs(across - np.float32(strip)), fp_d)) \
                * (1 - SEAM_DARKENING * _coverage(SEAM_WIDTH_M / 2 - np.abs(across), fp_d))
        edge = 1.5 * w + SHOULDER_M
        paved = _coverage(edge - np.abs(d), fp_d)
        gravel = _coverage(edge + GRAVEL_M - np.abs(d), fp_d)[..., None]
        color = GRASS + gravel * (GRAVEL - GRASS)
        color += paved[..., None] * (pavement[..., None] - color)
        wear = cv2.remap(self._wear, u, v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
        strength = np.float32(scene.paint_contrast) * wear
        half = LINE_WIDTH_M / 2
        dash = _coverage(DASH_M / 2 - np.abs(_wrap(s_abs, DASH_M + GAP_M) - DASH_M / 2), fp_s)
        yellow = _coverage(half - np.abs(d + np.float32(w / 2)), fp_d) * strength
        white = (_coverage(half - np.abs(d - np.float32(w / 2)), fp_d) * dash
                 + _coverage(half - np.abs(np.abs(d) - np.float32(1.5 * w)), fp_d)) * strength
        color += yellow[..., None] * (YELLOW - color)
        color += white[..., None] * (WHITE - color)
        light = 1 + fine * detail + coarse
        if self._shadow is not None:
            light *= 1 - cv2.remap(self._shadow, *self._texel(self._shadow, SHADOW_RES_M, s_rel, d, s_v),
                                   cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
        if scene.overpass_spacing_m is not None:
            spacing = scene.overpass_spacing_m
            along = _wrap(s_abs - d * np.float32(OVERPASS_SLANT), spacing) - np.float32(spacing / 2)
            light *= 1 - OVERPASS_DEPTH * _coverage(OVERPASS_SHADOW_M / 2 - np.abs(along), fp_s)
        for _, _, vehicle, s_c in boxes:
            under = _coverage(np.minimum(vehicle.length_m / 2 + 0.3 - np.abs(s_rel - np.float32(s_c - s_v)),
                                         vehicle.width_m / 2 + 0.1 - np.abs(d - np.float32(vehicle.d))),
                              np.maximum(fp_d, fp_s))
            light *= 1 - VEHICLE_SHADOW_DEPTH * under
        fog = self._fog
        color *= (light * (1 - fog))[..., None]
        color += HAZE * fog[..., None]
        return color

    @staticmethod
    def _texel(tile: np.ndarray, resolution_m: float, s_rel: np.ndarray, d: np.ndarray,
               s_v: float) -> tuple[np.ndarray, np.ndarray]:
        """Texel coordinates of a world-fixed tiled texture, wrapped into the tile (remap is slow
        far outside its source; BORDER_WRAP then only blends the seam)."""
        origin = np.float32(s_v % (tile.shape[0] * resolution_m))
        rows, cols = tile.shape
        return (_wrap(d * np.float32(1 / resolution_m), cols),
                _wrap((s_rel + origin) * np.float32(1 / resolution_m), rows))

    def _paint_sky(self, heading: float) -> np.ndarray:
        """Sky with a treeline that pans with the heading (only its rows are recomputed)."""
        sky = self._sky.copy()
        rows = self._tree_rows
        azimuth = np.mod(self._azimuth[rows] + np.float32(heading), 2 * np.pi) / (2 * np.pi) * len(self._treeline)
        height = self._treeline[np.clip(azimuth.astype(np.int32), 0, len(self._treeline) - 1)]
        elevation = self._elevation[rows]
        sky[rows][(elevation > -TREE_ELEVATION_RAD[0]) & (elevation < height)] = TREES
        return sky

    def frame(self, index: int) -> RenderedFrame:
        """Render frame `index` and its ground truth."""
        scene = self.scene
        time_s = index / scene.fps
        s_v, offset = self._vehicle_s(time_s), self._offset(time_s)
        _, _, heading, curvature = self.road.at(s_v)
        table, s_first = self._local_table(s_v, offset)
        s_rel, d = self._curvilinear(table, s_first)
        boxes = self._vehicle_boxes(time_s, s_v, offset)
        image = self._paint_sky(heading)
        np.copyto(image[self._top:], self._paint_road(s_rel, d, s_v, boxes), where=self._road)
        frame = cv2.convertScaleAbs(image, alpha=255.0)
        occluded = self._draw_vehicles(frame, boxes)
        if self._hood is not None:
            hood, color = self._hood
            np.copyto(frame, color, where=hood[..., None])
            occluded[hood] = 255
        exposure = 1 + scene.brightness_variation * (
            0.7 * math.sin(2 * math.pi * time_s / 7.0 + self._exposure_phase[0])
            + 0.3 * math.sin(2 * math.pi * time_s / 2.3 + self._exposure_phase[1]))
        frame = cv2.multiply(frame, self._vignette, scale=exposure, dtype=cv2.CV_8U)
        sigma = OPTICS_BLUR_SIGMA_PX * scene.size[0] / REFERENCE_WIDTH_PX
        frame = cv2.GaussianBlur(frame, (0, 0), sigma)
        if self._noise is not None:
            bank, offsets = self._noise
            start = offsets[index % len(offsets)]
            frame = cv2.add(frame, bank[start: start + scene.size[1]], dtype=cv2.CV_8U)
        truth = self._truth(index, time_s, table, s_first, offset, curvature, occluded)
        return RenderedFrame(frame, truth)

    def _truth(self, index: int, time_s: float, table: np.ndarray, s_first: float, offset: float,
               curvature: float, occluded: np.ndarray) -> dict[str, Any]:
        w, h = self.scene.size
        grid = s_first + TABLE_STEP_M * np.arange(len(table))
        s = np.arange(*TRUTH_RANGE_M, TRUTH_STEP_M)
        x, y, c, sn = (np.interp(s, grid, table[:, i].astype(np.float64)) for i in range(4))
        lines = {}
        lane_width = self.scene.lane_width_m
        lane = self.lane_index(offset)
        for name, center in (("left_x", (lane - 0.5) * lane_width), ("right_x", (lane + 0.5) * lane_width)):
            local = np.stack([x + center * c, y - center * sn, np.full_like(s, -self.mount.height_m)], axis=1)
            cam = local @ self.mount.rotation.T
            undistorted = self._pinhole(cam)
            # The lens polynomial folds back far outside the frame; keep to the calibrated field.
            inside = (np.abs(undistorted[:, 0] - w / 2) < 0.6 * w) & (np.abs(undistorted[:, 1] - h / 2) < 0.6 * h)
            polyline = self.camera.distort_points(undistorted[inside])
            xs = x_at_rows(polyline, self.rows.astype(np.float64)) if len(polyline) > 1 else [None] * len(self.rows)
            lines[name] = [
                v if v is not None and 0 <= v <= w - 1 and not occluded[row, round(v)] else None
                for v, row in zip(xs, self.rows)
            ]
        return {
            "frame": index,
            "time_s": round(time_s, 6),
            "detected": True,
            "source": "truth",
            "curvature_1pm": round(curvature, 8),
            "radius_m": round(radius_from_curvature(curvature), 2),
            "offset_m": round(offset - lane * lane_width, 4),
            "lane_width_m": round(lane_width, 4),
            "lane_index": lane,
            "confidence": 1.0,
            "rows": [int(r) for r in self.rows],
            **lines,
        }

    def frames(self) -> Iterator[RenderedFrame]:
        for index in range(self.scene.frame_count):
            yield self.frame(index)


@dataclass(frozen=True)
class RenderSummary:
    """What `render_clip` wrote."""

    video: Path
    truth: Path
    frames: int
    seconds: float


def renderer_for(scene: Scene, config: LanetrackConfig, camera: str = PRESET_CAMERA) -> Renderer:
    """A renderer for one of CAMERAS, or (PRESET_CAMERA) for the camera and perspective preset of
    a lanetrack config; KeyError lists the names."""
    if camera == PRESET_CAMERA:
        return Renderer(scene, preset_rig(scene, config))
    if camera not in CAMERAS:
        raise KeyError(f"unknown camera {camera!r}; choose from {', '.join([PRESET_CAMERA, *CAMERAS])}")
    return Renderer(scene, CAMERAS[camera].rig(scene.size))


def render_clip(scene: Scene, config: LanetrackConfig, video: Path | str, truth: Path | str, *,
                overwrite: bool = False, camera: str = PRESET_CAMERA) -> RenderSummary:
    """Render a scene to an H.264 MP4 and its ground-truth JSONL (both complete or neither)."""
    started = time.perf_counter()
    renderer = renderer_for(scene, config, camera)
    info = VideoInfo(scene.size[0], scene.size[1], scene.fps, scene.frame_count)
    # the truth writer is the outer context, so an encoder failure (raised as the video sink
    # exits) reaches it too and neither file is kept
    with TelemetryWriter(truth, overwrite=overwrite) as writer, \
            VideoSink(video, info, preset="medium", crf=scene.crf, overwrite=overwrite) as sink:
        for rendered in renderer.frames():
            sink.write(rendered.image)
            writer.write(rendered.truth)
    return RenderSummary(Path(video), Path(truth), scene.frame_count, time.perf_counter() - started)
