"""The synthetic renderer: a scene filmed by a rig, as dashcam frames with exact lane ground truth.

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
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from lanetrack.config import LanetrackConfig
from lanetrack.geometry.birdseye import x_at_rows
from lanetrack.geometry.measure import radius_from_curvature
from lanetrack.io.video import VideoInfo, VideoSink
from lanetrack.outputs.telemetry import TelemetryWriter
from lanetrack.synth.paint import (
    ASPHALT_GRAY, COARSE_RES_M, COARSE_TILE_PX, CONCRETE_GRAY, DASH_M, DASHBOARD, DASHBOARD_SIZE,
    EDGE_SUBDIVISIONS, GAP_M, GLASS, GRASS, GRAVEL, GRAVEL_M, HAZE, HOOD, HOOD_SHEEN, HOOD_SHEEN_PX, JOINT_DARKENING, JOINT_SPACING_M,
    JOINT_WIDTH_M, LINE_WIDTH_M, NEAR_PLANE_M, NOISE_BANK_HEIGHTS, NOISE_OFFSETS, OPTICS_BLUR_SIGMA_PX,
    OVERPASS_DEPTH, OVERPASS_SHADOW_M, OVERPASS_SLANT, REFERENCE_WIDTH_PX, SHADOW_DEPTH, SHADOW_RES_M,
    SHADOW_TILE_PX, SHOULDER_M, TEXTURE_RES_M, TEXTURE_TILE_PX, TREES, TREE_ELEVATION_RAD,
    VEHICLE_SHADOW_DEPTH, VIGNETTE, WHITE, YELLOW, ZENITH, coverage, footprints, scene_light, surface_marks,
    value_noise, wrap,
)
from lanetrack.synth.rig import CAMERAS, PRESET_CAMERA, Rig, preset_rig
from lanetrack.synth.road import BEHIND_M, TABLE_STEP_M, Vehicle, build_road, curvature_knots
from lanetrack.synth.scenarios import Scene

# Sampling of the world.
MAX_RANGE_M = 250.0  # road drawn up to here, fading into haze
NEWTON_STEPS = 3
TRUTH_RANGE_M = (0.5, 150.0)  # centerline span projected for the ground truth
TRUTH_STEP_M = 0.05
MIN_DEPTH_M = 0.3  # vehicle corners closer than this to the image plane are not drawn

# A vehicle as drawn: its distance from the camera (m), its faces that face the camera (axis 0
# ends, 1 sides, 2 roof; camera-frame quads), the vehicle and its s along the road.
Box = tuple[float, list[tuple[int, np.ndarray]], Vehicle, float]


@dataclass(frozen=True)
class RenderedFrame:
    """One frame before encoding, with its ground-truth record (the telemetry format)."""

    image: np.ndarray
    truth: dict[str, Any]


class Renderer:
    """Renders the frames of one scene; `frame(i)` is deterministic for a scene and seed."""

    def __init__(self, scene: Scene, rig: Rig) -> None:
        self.scene = scene
        self.camera = rig.camera
        self.mount = rig.mount
        self.rows = rig.rows
        self._hood = self._hood_layer(rig.hood_top)
        self._dashboard = self._dashboard_layer() if scene.dashboard else None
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
        fine = value_noise(rng, tile, [128, 256]) * 0.7 + rng.standard_normal(tile).astype(np.float32) * 0.3
        self._fine = cv2.GaussianBlur(fine, (0, 0), 0.8) * 0.09 * self.scene.asphalt_texture
        coarse_shape = (COARSE_TILE_PX, COARSE_TILE_PX)
        self._coarse = value_noise(rng, coarse_shape, [8, 16, 32]) * 0.08 * self.scene.asphalt_texture
        self._wear = (value_noise(rng, tile, [64, 128]) + 1) / 2
        wear_level = np.quantile(self._wear, self.scene.paint_wear) if self.scene.paint_wear else -1.0
        self._wear = np.clip((self._wear - wear_level) / 0.05, 0, 1).astype(np.float32)
        shadow = value_noise(rng, (SHADOW_TILE_PX, SHADOW_TILE_PX), [16, 32, 128])
        if self.scene.shadows:
            level = np.quantile(shadow, 1 - self.scene.shadows)
            self._shadow = np.clip((shadow - level) / 0.03, 0, 1).astype(np.float32) * SHADOW_DEPTH
        else:
            self._shadow = None
        self._treeline = rng.uniform(*TREE_ELEVATION_RAD) * (1 + 0.5 * value_noise(rng, (1, 720), [12, 48])[0])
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
            blue, green, red = (float(c) for c in rng.uniform(0.1, 0.85, 3))
            out.append(Vehicle(s_when - speed * when, speed, -w if oncoming else w,
                               rng.uniform(9, 14) if truck else rng.uniform(4.2, 4.9),
                               2.4 if truck else rng.uniform(1.7, 1.9),
                               3.2 if truck else rng.uniform(1.4, 1.6), (blue, green, red)))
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
        light = (1 - VIGNETTE * r2 / 2) * scene_light(self.scene, self._azimuth, distance, visible)
        self._vignette = np.repeat(light.astype(np.float32)[..., None], 3, axis=2)
        self._noise = self._noise_bank(np.random.default_rng(self.scene.seed))

    def _dashboard_layer(self) -> np.ndarray:
        """The dashboard's pixels: a dark panel over the lower left, its top edge sloping up
        toward the image's left edge (fixed in every frame; its color is DASHBOARD)."""
        w, h = self.scene.size
        mask = np.zeros((h, w), np.uint8)
        top, right = round(h * (1 - DASHBOARD_SIZE[1])), round(w * DASHBOARD_SIZE[0])
        cv2.fillPoly(mask, [np.array([[0, top - h // 20], [right, top + h // 20], [right, h], [0, h]], np.int32)], 255)
        return mask > 0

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
        cv2.randn(bank, 0, self.scene.noise_sigma)  # type: ignore[call-overload]  # the stubs lack scalar mean and std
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
        raise AssertionError("unreachable")

    def _vehicle_boxes(self, time_s: float, s_v: float, offset: float) -> list[Box]:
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
            points = []
            for a, b, z in np.ndindex(2, 2, 2):
                p = np.array([xc, yc]) + (a - 0.5) * vehicle.length_m * tangent + (b - 0.5) * vehicle.width_m * normal
                dx, dy = p[0] - ox, p[1] - oy
                local = np.array([dx * c0 - dy * s0, dx * s0 + dy * c0, z * vehicle.height_m - height])
                points.append(rot @ local)
            corners = np.array(points).reshape(2, 2, 2, 3)
            if np.any(corners[..., 2] < MIN_DEPTH_M):
                continue
            center = corners.mean(axis=(0, 1, 2))
            faces: list[tuple[int, np.ndarray]] = []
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

    def _draw_vehicles(self, image: np.ndarray, boxes: list[Box]) -> np.ndarray:
        """Paint the boxes far to near; returns the mask of pixels they cover."""
        mask = np.zeros(image.shape[:2], np.uint8)
        shift = 4
        for _, faces, vehicle, _ in boxes:
            for axis, quad in faces:
                edges = np.array([quad[i] + (quad[(i + 1) % 4] - quad[i]) * f
                                  for i in range(4) for f in np.linspace(0, 1, EDGE_SUBDIVISIONS, endpoint=False)])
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

    def _paint_road(self, s_rel: np.ndarray, d: np.ndarray, s_v: float, boxes: list[Box]) -> np.ndarray:
        """Road colors of the band from (s, d); gray quantities stay single-channel for speed."""
        scene, w = self.scene, self.scene.lane_width_m
        s_abs = s_rel + np.float32(s_v)
        fp_d = np.maximum(footprints(d), 1e-3)
        fp_s = np.maximum(footprints(s_abs), 1e-3)
        # Texture fades out where a pixel covers many texels (it would only alias).
        detail = np.clip(1 - fp_s / 0.6, 0, 1)
        u, v = self._texel(self._fine, TEXTURE_RES_M, s_rel, d, s_v)
        fine = cv2.remap(self._fine, u, v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
        coarse = cv2.remap(self._coarse, *self._texel(self._coarse, COARSE_RES_M, s_rel, d, s_v),
                           cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
        index = np.clip((s_abs / TABLE_STEP_M).astype(np.int32), 0, len(self._concrete_edge) - 1)
        concrete = coverage(d - self._concrete_edge[index], fp_d)
        joints = concrete * coverage(
            JOINT_WIDTH_M / 2 - np.abs(wrap(s_abs, JOINT_SPACING_M) - JOINT_SPACING_M / 2), fp_s)
        pavement = (ASPHALT_GRAY + concrete * (CONCRETE_GRAY - ASPHALT_GRAY)) * (1 - JOINT_DARKENING * joints)
        pavement = surface_marks(pavement, d, s_abs, fp_d, scene)
        edge = 1.5 * w + SHOULDER_M
        paved = coverage(edge - np.abs(d), fp_d)
        gravel = coverage(edge + GRAVEL_M - np.abs(d), fp_d)[..., None]
        color = GRASS + gravel * (GRAVEL - GRASS)
        color += paved[..., None] * (pavement[..., None] - color)
        wear = cv2.remap(self._wear, u, v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
        strength = np.float32(scene.paint_contrast) * wear
        half = LINE_WIDTH_M / 2
        dash = coverage(DASH_M / 2 - np.abs(wrap(s_abs, DASH_M + GAP_M) - DASH_M / 2), fp_s)
        yellow = coverage(half - np.abs(d + np.float32(w / 2)), fp_d) * strength
        white = (coverage(half - np.abs(d - np.float32(w / 2)), fp_d) * dash
                 + coverage(half - np.abs(np.abs(d) - np.float32(1.5 * w)), fp_d)) * strength
        gain = np.float32(scene.paint_gain)
        color += yellow[..., None] * (YELLOW * gain - color)
        color += white[..., None] * (WHITE * gain - color)
        light = 1 + fine * detail + coarse
        if self._shadow is not None:
            light *= 1 - cv2.remap(self._shadow, *self._texel(self._shadow, SHADOW_RES_M, s_rel, d, s_v),
                                   cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
        if scene.overpass_spacing_m is not None:
            spacing = scene.overpass_spacing_m
            along = wrap(s_abs - d * np.float32(OVERPASS_SLANT), spacing) - np.float32(spacing / 2)
            light *= 1 - OVERPASS_DEPTH * coverage(OVERPASS_SHADOW_M / 2 - np.abs(along), fp_s)
        for _, _, vehicle, s_c in boxes:
            under = coverage(np.minimum(vehicle.length_m / 2 + 0.3 - np.abs(s_rel - np.float32(s_c - s_v)),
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
        return (wrap(d * np.float32(1 / resolution_m), cols),
                wrap((s_rel + origin) * np.float32(1 / resolution_m), rows))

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
        if self._dashboard is not None:
            frame[self._dashboard] = cv2.convertScaleAbs(DASHBOARD, alpha=255.0).ravel()
            occluded[self._dashboard] = 255
        sigma = OPTICS_BLUR_SIGMA_PX * scene.blur_scale * scene.size[0] / REFERENCE_WIDTH_PX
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
